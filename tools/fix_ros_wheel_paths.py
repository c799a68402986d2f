"""Rewrite the build-machine include paths baked into the ROS 2 wheels' CMake exports.

The ``ros-jazzy-*`` wheels are built under ``/opt/python/cp311-cp311`` and some of
their exported CMake target files name that interpreter's include folder and its
numpy include folder; building any interface package against them fails until
those paths point at this interpreter's.  Idempotent: a second run changes nothing.
"""

from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

import numpy

BUILD_PREFIX = "/opt/python/cp311-cp311"
PYTHON_TAG = f"python{sys.version_info.major}.{sys.version_info.minor}"


def replacements() -> dict:
    """Map each baked-in path to this interpreter's equivalent (longest first)."""
    site = f"{BUILD_PREFIX}/lib/{PYTHON_TAG}/site-packages"
    return {
        f"{site}/numpy/_core/include": numpy.get_include(),
        f"{site}/numpy/core/include": numpy.get_include(),
        f"{BUILD_PREFIX}/include/{PYTHON_TAG}": sysconfig.get_paths()["include"],
    }


def fix_prefix(prefix: Path) -> list:
    """Patch every ``share/*/cmake/*.cmake`` under ``prefix``; return the files changed."""
    changed = []
    table = replacements()
    for path in sorted(prefix.glob("share/*/cmake/*.cmake")):
        text = path.read_text()
        if BUILD_PREFIX not in text:
            continue
        new = text
        for old, good in table.items():
            new = new.replace(old, good)
        if new != text:
            path.write_text(new)
            changed.append(path)
    return changed


def main(argv=None) -> int:
    """Patch the prefix given as the only argument (default: this interpreter's)."""
    argv = sys.argv[1:] if argv is None else argv
    prefix = Path(argv[0]) if argv else Path(sys.prefix)
    changed = fix_prefix(prefix)
    print(f"fixed include paths in {len(changed)} CMake file(s) under {prefix}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
