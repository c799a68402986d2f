"""The nodes' config files are ROS 2 params files: ``--params-file`` takes them and a
user's own, and a key that is no parameter of the node is refused (exit 2).

Isolated domain and loopback discovery come from conftest; every process runs in
its own session and is killed (with its group) when a test ends.
"""

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.ros
pytest.importorskip("rclpy")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from ros_support import BIN, REPO, VENV  # noqa: E402

from gatgs_ros.config import load_config, load_node_config  # noqa: E402

INSTALLED = VENV / "share" / "gatgs_ros" / "config"
NODES = ("grid_sim", "agent")
RUN_TIMEOUT_S = 90
# grid_sim on a preset with nobody to wait for: gives up after the startup timeout.
ALONE = ["-p", "preset:=20x20_10", "-p", "startup_timeout_s:=1.0"]
# One robot with a goal of its own and random weights: starts without a case or model.
ROBOT = ["-p", "robot_id:=3", "-p", "goal:=[1, 1]", "-p", "model:=untrained"]


def _raw(path):
    return yaml.safe_load(Path(path).read_text())


def _popen(exe, args):
    return subprocess.Popen([str(BIN / exe), "--ros-args", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def _kill(proc):
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    proc.wait()


def _run(exe, args):
    """Run ``exe --ros-args ARGS`` to its end; return (exit code, output)."""
    proc = _popen(exe, args)
    try:
        out, _ = proc.communicate(timeout=RUN_TIMEOUT_S)
        return proc.returncode, out
    finally:
        _kill(proc)


def _params_file(path, params, target="/**"):
    path.write_text(yaml.safe_dump({target: {"ros__parameters": params}}))
    return path


def _assert_refused(code, out, key, suggestion):
    fatal = [line for line in out.splitlines() if "FATAL" in line]
    assert code == 2, out
    assert len(fatal) == 1 and f"'{key}'" in fatal[0], out
    assert f"did you mean '{suggestion}'" in fatal[0], out
    assert "Traceback" not in out, out


@pytest.mark.parametrize("node", NODES)
def test_loader_gives_the_flat_parameters_of_the_params_file(node, tmp_path, monkeypatch):
    """Check load_config/load_node_config unwrap ``/**: ros__parameters:`` (any node entry)."""
    raw = _raw(REPO / "config" / f"{node}.yaml")
    assert list(raw) == ["/**"] and list(raw["/**"]) == ["ros__parameters"]
    params = raw["/**"]["ros__parameters"]
    assert params and not any(isinstance(v, dict) for v in params.values())
    assert load_config(node) == load_node_config(node) == params
    assert _raw(INSTALLED / f"{node}.yaml") == raw, "installed copy is stale: bootstrap"
    # The same parameters under a node name (or flat, as before) load the same.
    _params_file(tmp_path / f"{node}.yaml", params, target=node)
    monkeypatch.setenv("GATGS_CONFIG_DIR", str(tmp_path))
    assert load_node_config(node) == load_config(node) == params
    assert load_node_config(node, {"qos_depth": 3})["qos_depth"] == 3
    (tmp_path / f"{node}.yaml").write_text(yaml.safe_dump(params))
    assert load_config(node) == params
    with pytest.raises(ValueError, match="ROS 2 params file"):
        load_node_config(node)


@pytest.mark.timeout(120)
def test_grid_sim_takes_the_installed_params_file(tmp_path):
    """Check the installed grid_sim.yaml loads: the run is the defaults' (startup timeout)."""
    out_file = tmp_path / "r.json"
    code, out = _run("grid_sim", ["--params-file", INSTALLED / "grid_sim.yaml", *ALONE,
                                  "-p", "time_limit:=5", "-p", f"result_file:={out_file}"])
    assert code == 1, out
    result = json.loads(out_file.read_text())
    assert result["startup_missing"] == list(range(10)) and not result["success"]
    assert result["steps"] == 0 and "never connected" in result["message"]
    assert result["time_limit"] == 5 and result["time_limit_source"] == "given"
    defaults = load_node_config("grid_sim")
    assert result["shield"] == load_config("sim")["shielding"]["shield"]
    assert defaults["shield"] == load_config("sim")["shielding"]["shield"]


@pytest.mark.timeout(120)
def test_grid_sim_takes_a_users_params_file(tmp_path):
    """Check a user's file (node entry ``grid_sim``) over the installed one takes effect."""
    out_file = tmp_path / "mine.json"
    mine = _params_file(tmp_path / "mine.yaml",
                        {"time_limit": 3, "result_file": str(out_file), "shield": "idle",
                         "preset": "20x20_10", "startup_timeout_s": 1},
                        target="grid_sim")
    code, out = _run("grid_sim", ["--params-file", INSTALLED / "grid_sim.yaml",
                                  "--params-file", mine])
    assert code == 1, out
    result = json.loads(out_file.read_text())
    assert result["time_limit"] == 3 and result["shield"] == "idle"
    assert result["startup_missing"] == list(range(10))


@pytest.mark.timeout(120)
def test_agent_takes_the_installed_params_file():
    """Check the installed agent.yaml loads: the robot starts, and stops on SIGINT."""
    proc = _popen("agent", ["--params-file", INSTALLED / "agent.yaml", *ROBOT])
    try:
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if "robot_id=3 started" in line:
                break
        assert any("robot_id=3 started" in line for line in lines), "".join(lines)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
    finally:
        _kill(proc)


@pytest.mark.timeout(120)
def test_agent_takes_a_users_params_file(tmp_path):
    """Check a user's ``/**`` file reaches the agent's settings (its robot id is refused)."""
    mine = _params_file(tmp_path / "mine.yaml",
                        {"robot_id": 12, "preset": "20x20_10", "model": "untrained"})
    code, out = _run("agent", ["--params-file", INSTALLED / "agent.yaml",
                               "--params-file", mine])
    fatal = [line for line in out.splitlines() if "FATAL" in line]
    assert code == 2 and len(fatal) == 1, out
    assert "robot id 12 is not in the case" in fatal[0], out


@pytest.mark.timeout(120)
@pytest.mark.parametrize("node, typo, suggestion, base", [
    ("grid_sim", "time_limt", "time_limit", ALONE),
    ("agent", "feature_timout_s", "feature_timeout_s", ROBOT),
])
@pytest.mark.parametrize("how", ["-p", "params-file"])
def test_misspelled_key_is_refused(node, typo, suggestion, base, how, tmp_path):
    """Check a key that is no parameter of the node: exit 2, one FATAL line naming it."""
    if how == "-p":
        args = ["--params-file", INSTALLED / f"{node}.yaml", *base, "-p", f"{typo}:=3"]
    else:
        target = "grid_sim" if node == "grid_sim" else "/**"
        mine = _params_file(tmp_path / "mine.yaml", {typo: 3, "qos_depth": 5}, target)
        args = [*base, "--params-file", mine]
    code, out = _run(node, args)
    _assert_refused(code, out, typo, suggestion)


@pytest.mark.timeout(120)
def test_agent_refuses_a_misspelled_key_aimed_at_one_robot(tmp_path):
    """Check a params file entry for ``/robot_3/agent`` alone is checked too."""
    mine = _params_file(tmp_path / "mine.yaml", {"exit_on_episod_end": False},
                        target="/robot_3/agent")
    code, out = _run("agent", [*ROBOT, "--params-file", mine])
    _assert_refused(code, out, "exit_on_episod_end", "exit_on_episode_end")


@pytest.mark.timeout(120)
def test_ros_own_parameters_are_not_refused(tmp_path):
    """Check use_sim_time (set by -p or a file) is no error."""
    mine = _params_file(tmp_path / "mine.yaml", {"use_sim_time": False})
    out_file = tmp_path / "r.json"
    code, out = _run("grid_sim", [*ALONE, "-p", "time_limit:=5", "-p", "use_sim_time:=false",
                                  "--params-file", mine, "-p", f"result_file:={out_file}"])
    assert code == 1 and out_file.is_file(), out
    assert "FATAL" not in out


@pytest.mark.parametrize("node", ["grid_sim", "agent"])
def test_missing_or_broken_params_file_is_one_fatal_line(node, tmp_path):
    """Check a --params-file that does not exist or is not YAML: exit 2, no traceback."""
    broken = tmp_path / "broken.yaml"
    broken.write_text("/**: {ros__parameters: [unclosed\n")
    for path in (tmp_path / "missing.yaml", broken):
        code, out = _run(node, ["--params-file", path])
        fatal = [line for line in out.splitlines() if "FATAL" in line]
        assert code == 2, out
        assert len(fatal) == 1 and "params file" in fatal[0], out
        assert "Traceback" not in out, out
