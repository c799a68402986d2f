"""Free ROS domain ids, taken through the lock files ``scripts/run_episode.sh`` uses.

A fleet needs a domain id no other fleet on the machine uses (two fleets on one
domain reject each other's episodes, and the later one gives up).  An id is
taken while a process holds an exclusive ``flock`` on
``$GATGS_LOCK_DIR/domain_<id>.lock`` (default ``${TMPDIR:-/tmp}/gatgs_ros_domains``);
the kernel drops the lock when the holder exits, however it exits.  The shell
script and the Python callers (the test suite, the benchmarks) share the files,
so none of them lands on a domain another one holds.  No rclpy here.
"""

from __future__ import annotations

import fcntl
import os
import random
from pathlib import Path
from typing import IO, Optional, Tuple

DOMAINS = range(1, 101)  # avoids the default 0; every RMW supports these


def lock_dir() -> Path:
    """Return the folder of the lock files (``$GATGS_LOCK_DIR`` or the default)."""
    return Path(os.environ.get("GATGS_LOCK_DIR")
                or Path(os.environ.get("TMPDIR", "/tmp")) / "gatgs_ros_domains")


def take_free_domain(folder: Optional[Path] = None) -> Tuple[int, IO]:
    """Lock a free domain id; return it and the open lock file (close it to free it).

    The ids are tried from a random start, as the script does.  Raises
    ``RuntimeError`` when every id is taken.
    """
    folder = Path(folder) if folder is not None else lock_dir()
    if not folder.is_dir():
        folder.mkdir(parents=True, exist_ok=True)
        folder.chmod(0o1777)  # as run_episode.sh makes it: every user's runs lock here
    first = random.SystemRandom().randrange(len(DOMAINS))
    for k in range(len(DOMAINS)):
        domain = DOMAINS[(first + k) % len(DOMAINS)]
        handle = open(folder / f"domain_{domain}.lock", "a")  # noqa: SIM115 (held)
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return domain, handle
    raise RuntimeError(f"no free ROS domain id in {DOMAINS.start}..{DOMAINS.stop - 1} "
                       f"(locks in {folder})")
