"""Test-run isolation: a ROS domain of our own and loopback-only discovery.

Set before any test imports rclpy, so every node of this run (in-process or a
spawned executable, which inherits the environment) talks only to the others.
"""

import os
import random
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
VENV = Path(os.environ.get("GATGS_VENV", REPO / ".venv"))

# Domain ids 1..100 avoid the default 0 and stay in the range every RMW supports.
os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 100)))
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
