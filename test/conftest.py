"""Test-run isolation: a ROS domain of our own and loopback-only discovery.

Set before any test imports rclpy, so every node of this run (in-process or a
spawned executable, which inherits the environment) talks only to the others.
Each test process (each pytest-xdist worker too) takes a free domain id with
:func:`gatgs_ros.ros.domains.take_free_domain` (the lock files
``scripts/run_episode.sh`` uses), held until the process exits, so neither a
parallel worker nor an episode a user starts meanwhile lands on it.  A
``ROS_DOMAIN_ID`` of the shell is not used: the tests must never talk to a real
fleet.

Fast DDS is held to UDPv4 on loopback (``FASTDDS_BUILTIN_TRANSPORTS``): the suite
SIGKILLs and SIGSTOPs robots on purpose, and a participant of the shared-memory
transport that exits uncontrolled can leave ``/dev/shm`` in a state where the
next process hangs creating its participant (eProsima/Fast-DDS#1144, #2051); a
robot started by a later test then never connects.  The data the nodes exchange
is the same on either transport; the multi-host tests run on UDP anyway.
"""

import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
VENV = Path(os.environ.get("GATGS_VENV", REPO / ".venv"))
sys.path.insert(0, str(REPO))
from gatgs_ros.ros.domains import take_free_domain  # noqa: E402 (after the path)

_DOMAIN, _DOMAIN_LOCK = take_free_domain()  # held for the process's life
os.environ["ROS_DOMAIN_ID"] = str(_DOMAIN)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
os.environ["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
if str(VENV) not in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(
        p for p in (str(VENV), os.environ.get("AMENT_PREFIX_PATH")) if p)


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
    from gatgs_ros.settings import dataset_config, expert_settings  # noqa: PLC0415
    from gatgs_ros.training import dataset as ds  # noqa: PLC0415 (imports torch)

    root = tmp_path_factory.mktemp("data")
    ds.generate(root, dataset_config("quick", {"maps": 4, "cases_per_map": 3}),
                expert_settings().ecbs, workers=1, progress=False)
    return root


@pytest.fixture(scope="session")
def model(tmp_path_factory):
    """Return the ROS tests' GAT-GS checkpoint (``ros_support.model_for_tests``), made once."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from ros_support import model_for_tests  # noqa: PLC0415 (imports torch)

    return model_for_tests(tmp_path_factory.mktemp("models"))
