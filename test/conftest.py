"""Test-run isolation: a ROS domain of our own and loopback-only discovery.

Set before any test imports rclpy, so every node of this run (in-process or a
spawned executable, which inherits the environment) talks only to the others.
Each test process (each pytest-xdist worker too) takes a free domain id the way
``scripts/run_episode.sh`` does: the lock file of that id under
``$GATGS_LOCK_DIR``, held until the process exits, so neither a parallel worker
nor an episode a user starts meanwhile lands on it.  A ``ROS_DOMAIN_ID`` of the
shell is not used: the tests must never talk to a real fleet.
"""

import fcntl
import os
import random
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
VENV = Path(os.environ.get("GATGS_VENV", REPO / ".venv"))


def _take_free_domain() -> int:
    """Lock and return a free ROS domain id of 1..100 (avoids 0; every RMW has them)."""
    folder = Path(os.environ.get("GATGS_LOCK_DIR")
                  or Path(os.environ.get("TMPDIR", "/tmp")) / "gatgs_ros_domains")
    if not folder.is_dir():
        folder.mkdir(parents=True, exist_ok=True)
        folder.chmod(0o1777)  # as run_episode.sh makes it: every user's runs lock here
    first = random.SystemRandom().randrange(100)
    for k in range(100):
        domain = (first + k) % 100 + 1
        handle = open(folder / f"domain_{domain}.lock", "a")  # noqa: SIM115 (held)
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _DOMAIN_LOCKS.append(handle)  # open for the process's life: the id stays taken
        return domain
    raise RuntimeError(f"no free ROS domain id in 1..100 (locks in {folder})")


_DOMAIN_LOCKS = []
os.environ["ROS_DOMAIN_ID"] = str(_take_free_domain())
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
if str(VENV) not in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(
        p for p in (str(VENV), os.environ.get("AMENT_PREFIX_PATH")) if p)
sys.path.insert(0, str(REPO))


@pytest.fixture(scope="session")
def ros_prefix() -> Path:
    """Return the ROS prefix holding the built packages (the project venv)."""
    return VENV


@pytest.fixture
def rclpy_context():
    """Yield an initialised rclpy context of its own, shut down after the test."""
    rclpy = pytest.importorskip("rclpy")
    context = rclpy.context.Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.fixture(scope="session")
def data_dir(tmp_path_factory):
    """Return a tiny training dataset (quick preset, 4 maps x 3 cases) the tests share."""
    from gatgs_ros.training import dataset as ds  # noqa: PLC0415 (imports torch)

    root = tmp_path_factory.mktemp("data")
    ds.generate(root, ds.dataset_config("quick", {"maps": 4, "cases_per_map": 3}),
                workers=1, progress=False)
    return root


@pytest.fixture(scope="session")
def model(tmp_path_factory):
    """Return the ROS tests' GAT-GS checkpoint (``ros_support.model_for_tests``), made once."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from ros_support import model_for_tests  # noqa: PLC0415 (imports torch)

    return model_for_tests(tmp_path_factory.mktemp("models"))
