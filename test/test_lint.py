"""ament-style lint: flake8 at line length 99 and pep257 docstrings over the package."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
TARGETS = [t for t in ("gatgs_ros", "setup.py", "bench", "tools", "test") if (REPO / t).exists()]
MAX_LINE = 99
# The checks ament_pep257 leaves off (missing docstrings in modules, packages, magic
# methods and __init__; the conflicting blank-line and summary-line placements).
PEP257_IGNORE = "D100,D104,D105,D107,D203,D212,D213,D404"


def _run(*args):
    return subprocess.run([sys.executable, "-m", *args], cwd=REPO, capture_output=True,
                          text=True)


def test_flake8():
    result = _run("flake8", f"--max-line-length={MAX_LINE}", *TARGETS)
    assert result.returncode == 0, result.stdout + result.stderr


def test_pep257():
    result = _run("pydocstyle", "--convention=pep257", f"--add-ignore={PEP257_IGNORE}",
                  *TARGETS)
    assert result.returncode == 0, result.stdout + result.stderr
