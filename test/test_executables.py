"""The ROS executables are installed where ``ros2 run`` looks and stop cleanly on signals."""

import os
import signal
import subprocess

import pytest

pytestmark = pytest.mark.ros

START_TIMEOUT_S = 60
STOP_TIMEOUT_S = 30


def _start(exe, *args):
    return subprocess.Popen([str(exe), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=os.environ.copy())


def _wait_for_line(proc, needle):
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if needle in line:
            return lines
    return lines


@pytest.mark.parametrize("exe_name, args, banner", [
    ("agent", ["--ros-args", "-p", "robot_id:=3", "-p", "goal:=[1, 1]", "-p",
               "model:=untrained"], "robot_id=3 started"),
    ("grid_sim", ["--ros-args", "-p", "preset:=20x20_10", "-p", "time_limit:=10"],
     "grid_sim started"),
])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_executable_starts_and_stops_on_signal(ros_prefix, exe_name, args, banner, sig):
    exe = ros_prefix / "lib" / "gatgs_ros" / exe_name
    assert exe.is_file() and os.access(exe, os.X_OK), f"{exe} missing: run make setup"
    proc = _start(exe, *args)
    try:
        lines = _wait_for_line(proc, banner)
        assert any(banner in line for line in lines), "".join(lines)
        proc.send_signal(sig)
        assert proc.wait(timeout=STOP_TIMEOUT_S) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_gatgs_cli_in_venv(ros_prefix):
    out = subprocess.run([str(ros_prefix / "bin" / "gatgs"), "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "version" in out


def test_ament_index_lists_both_packages(ros_prefix):
    from ament_index_python.packages import get_packages_with_prefixes
    found = get_packages_with_prefixes()
    assert found.get("gatgs_ros") == str(ros_prefix)
    assert found.get("gatgs_msgs") == str(ros_prefix)
