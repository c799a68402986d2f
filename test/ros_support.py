"""Helpers of the ROS runtime tests: cases on disk, a model, and a fleet of processes.

Every process a test starts runs in its own session (process group) and is killed
in :meth:`Fleet.close`, which the tests call from ``finally``/``with``.  Waits have
timeouts only as hang guards; nothing asserts on timing.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from gatgs_ros.ros.params import ros_args

REPO = Path(__file__).resolve().parent.parent
VENV = Path(os.environ.get("GATGS_VENV", REPO / ".venv"))
BIN = VENV / "lib" / "gatgs_ros"
HANG_GUARD_S = 240.0
# Generous: a loaded 2-core machine must never miss a deadline in the equivalence runs.
CALM_STEP_DEADLINE_S = 60.0
CALM_AGENT = {"feature_timeout_s": 30.0}


def write_case(folder: Path, height: int, width: int, agents: int, seed: int,
               name: str = "case"):
    """Draw a random case, write it as ``.map``/``.scen``; return (map, scen, case)."""
    from gatgs_ros.core.cases import random_case, random_map
    from gatgs_ros.core.movingai import load_case, write_map, write_scen

    rng = np.random.default_rng(seed)
    gmap = random_map(height, width, 0.1, rng)
    case = random_case(gmap, agents, rng, name=name)
    folder.mkdir(parents=True, exist_ok=True)
    map_path, scen_path = folder / f"{name}.map", folder / f"{name}.scen"
    write_map(gmap, map_path)
    write_scen(case, scen_path, map_path.name)
    return map_path, scen_path, load_case(map_path, scen_path, allow_overlap=True)


def model_for_tests(folder: Path, variant: str = "gat_gs") -> Path:
    """Make the tests' checkpoint: an untrained net of fixed seed, made "lively".

    Untrained nets at the default init barely react to one agent more or less in
    the FOV, so GAT-GS would never communicate and the transfer counts would prove
    nothing; and a shipped model changes as training goes on.  This is
    ``build_net`` with seed 1 and gain 8 (the policy's lively untrained net),
    saved as a checkpoint so the agents load it as they load a trained one.
    """
    from gatgs_ros.policy.checkpoint import save_checkpoint
    from gatgs_ros.policy.model import build_net
    from gatgs_ros.settings import load_variant

    v = load_variant(variant)
    net = build_net(v.architecture(), seed=1, gain=8.0)
    return save_checkpoint(folder / f"{variant}_test.pt", net, v, {"made_by": "tests"})


def without_torch(folder: Path) -> Dict[str, str]:
    """Return an environment whose Python processes cannot import torch (it raises)."""
    blocker = folder / "no_torch" / "torch"
    blocker.mkdir(parents=True, exist_ok=True)
    (blocker / "__init__.py").write_text('raise ImportError("torch is blocked here")\n')
    env = os.environ.copy()
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(blocker.parent),
                                                      env.get("PYTHONPATH")]))
    return env


def in_process(case, model: Path, variant: str, time_limit: int, **shielding):
    """Run the in-process simulator on the same case, model and limit.

    ``shielding`` overrides keys of ``config/sim.yaml``'s ``shielding`` section
    (e.g. ``shield="idle"``), as grid_sim's and the agents' parameters do.
    """
    from gatgs_ros.settings import sim_settings
    from gatgs_ros.policy.api import Policy
    from gatgs_ros.policy.simulator import simulate

    settings = sim_settings().with_shielding(shielding)
    return simulate(case, Policy.load(model, variant), time_limit=time_limit, settings=settings)


def in_process_lifelong(case, model: Path, variant: str, tasks, horizon: int, **shielding):
    """:func:`in_process` for a lifelong episode under ``tasks`` (a list or a stream)."""
    from gatgs_ros.settings import sim_settings
    from gatgs_ros.policy.api import Policy
    from gatgs_ros.policy.simulator import simulate_lifelong

    settings = sim_settings().with_shielding(shielding)
    return simulate_lifelong(case, Policy.load(model, variant), tasks, horizon,
                             settings=settings)


def transfers_per_agent(episode) -> List[int]:
    """Features each agent received over the whole in-process episode."""
    n = len(episode.paths)
    return [sum(step[i] for step in episode.transfers) for i in range(n)]


def same_paths(rows) -> List[List[tuple]]:
    """Return trajectories as lists of tuples (JSON gives lists), for comparing."""
    return [[tuple(c) for c in p] for p in rows]


def expert_steps(episode) -> List[int]:
    """Count the expert-guided steps of each agent of an in-process episode."""
    return [sum(1 for step in episode.modes if step[i] == "expert")
            for i in range(len(episode.paths))]


def divergence(result, paths) -> str:
    """Say where a grid_sim result's trajectories leave ``paths`` and what the run saw.

    The message of a failed path comparison: the first step a robot differs, and
    the result's fields that tell a slow or disturbed run (its end, misses, lost
    robots, failed requests, rejections, startup and step times).
    """
    got = same_paths(result["trajectories"])
    want = same_paths(paths)
    steps = max(len(p) for p in got + want) if got + want else 0

    def cell(path, t):
        return path[t] if t < len(path) else None

    first = next(((t, i) for t in range(steps) for i, (g, w) in enumerate(zip(got, want))
                  if cell(g, t) != cell(w, t)), None)
    where = "no robot differs" if first is None else \
        f"robot {first[1]} differs first, at step {first[0]}"
    rejected = {k: v for k, v in result["rejected"]["by_reason"].items() if v}
    seen = {k: result.get(k) for k in ("message", "steps", "exit_code", "lost_robots",
                                       "startup_missing", "requests", "other_episodes",
                                       "strangers", "wall")}
    return f"{where}; {len(got)} trajectories against {len(want)}; rejected {rejected}; {seen}"


def assert_same_as_in_process(result, expected, code):
    """Assert a grid_sim result equals the in-process episode, with clean counts."""
    assert result["shield"]["shield"] == expected.shield
    assert same_paths(result["trajectories"]) == same_paths(expected.paths), \
        divergence(result, expected.paths)
    assert result["transfers_per_agent"] == transfers_per_agent(expected)
    assert result["comm_frequency"] == expected.comm_frequency
    assert result["expert_steps_per_agent"] == expert_steps(expected)
    assert result["expert_guided_steps"] == [
        [t for t, step in enumerate(expected.modes) if step[i] == "expert"]
        for i in range(len(expected.paths))]
    assert result["success"] == expected.success
    lifelong = expected.reached is not None  # runs its horizon: exit 0 either way
    assert code == (0 if expected.success or lifelong else 1)
    assert result["lifelong"] == lifelong
    if lifelong:
        assert result["reached"] == expected.reached
        assert result["throughput"] == expected.throughput
        assert (result["makespan"], result["flowtime"]) == (expected.makespan,
                                                            expected.flowtime)
    # A request may be sent again while a new peer is being discovered: sent >= transfers.
    assert result["requests"]["sent"] >= expected.comm_frequency
    assert result["requests"]["failed"] == result["requests"]["timed_out"] == 0
    check = result["cross_check"]
    assert check["consistent"] and not check["unverified"]
    assert check["received"] == check["served"] == check["matched"] == expected.comm_frequency
    kinds = result["messages_by_kind"]
    assert kinds["feature_request"] == result["requests"]["sent"]
    assert kinds["feature_reply"] == expected.comm_frequency
    assert kinds["sense"] == kinds["action"] == len(expected.paths) * (result["steps"] + 1)
    assert not result["lost_robots"] and sum(result["rejected"]["by_reason"].values()) == 0


def pids_of_run(run_dir: Path) -> List[int]:
    """Return the agent (every DIR/**/agent_pids) and grid_sim pids of a run_episode.sh run."""
    pids = []
    for listing in sorted(Path(run_dir).rglob("agent_pids")):
        pids += [int(line.split()[0]) for line in listing.read_text().split("\n")
                 if line.strip()]
    return pids + [int((Path(run_dir) / "grid_sim.pid").read_text())]


def alive(pid: int) -> bool:
    """Tell whether a process of this id exists and runs (a zombie has already exited).

    A SIGKILLed agent whose parent is gone is reparented to init and stays a
    zombie until init reaps it; it holds nothing, so it is no leftover.
    """
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def kill_leftovers(pids) -> None:
    """SIGKILL the process groups of ``pids`` (cleanup after a failed test)."""
    for pid in pids:
        try:
            os.killpg(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


class Proc:
    """One started process: its output is collected line by line in a thread."""

    def __init__(self, name: str, argv: Sequence[str], log: Path,
                 env: Optional[Dict[str, str]] = None):
        self.name = name
        self.log = log
        self.lines: List[str] = []
        self._cond = threading.Condition()
        self.popen = subprocess.Popen(
            [str(a) for a in argv], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, env=dict(env or os.environ), start_new_session=True)
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        with open(self.log, "w") as out:
            for line in self.popen.stdout:
                out.write(line)
                out.flush()
                with self._cond:
                    self.lines.append(line)
                    self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_for(self, pattern: str, timeout: float = HANG_GUARD_S) -> Optional[re.Match]:
        """Block until an output line matches ``pattern`` (or the process ends)."""
        regex = re.compile(pattern)
        end = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    found = regex.search(line)
                    if found:
                        return found
                seen = len(self.lines)
                if self.popen.poll() is not None and not self._thread.is_alive():
                    return None
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.5))

    def output(self) -> str:
        """Everything printed so far."""
        with self._cond:
            return "".join(self.lines)

    def kill(self, sig=signal.SIGKILL) -> None:
        """Send ``sig`` to the process group."""
        try:
            os.killpg(self.popen.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, grace: float = 10.0) -> None:
        """SIGTERM the group, then SIGKILL what is left; reap."""
        if self.popen.poll() is None:
            self.kill(signal.SIGTERM)
            try:
                self.popen.wait(grace)
            except subprocess.TimeoutExpired:
                pass
        self.kill(signal.SIGKILL)
        self.popen.wait()
        self._thread.join(5)


class Fleet:
    """grid_sim plus agent processes on one case (a context manager that cleans up)."""

    def __init__(self, folder: Path, case_args: Dict[str, object],
                 sim_params: Dict[str, object] = None, agent_params: Dict[str, object] = None,
                 agent_env: Optional[Dict[str, str]] = None):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.case_args = dict(case_args)
        self.sim_params = dict(sim_params or {})
        self.agent_params = dict(agent_params or {})
        self.agent_env = agent_env
        self.result_file = self.folder / "result.json"
        self.sim: Optional[Proc] = None
        self.agents: Dict[str, Proc] = {}

    def start_sim(self, **extra) -> Proc:
        """Start grid_sim on the case."""
        params = {**self.case_args, "result_file": self.result_file, **self.sim_params,
                  **extra}
        self.sim = Proc("grid_sim", [BIN / "grid_sim", *ros_args(params)],
                        self.folder / "grid_sim.log")
        return self.sim

    def start_agents(self, robot_ids: Sequence[int], tag: str = None, **extra) -> Proc:
        """Start one agent process hosting ``robot_ids``."""
        tag = tag or "agents_" + "_".join(str(i) for i in robot_ids)
        params = {**self.case_args, **self.agent_params, "robot_ids": list(robot_ids),
                  **extra}
        proc = Proc(tag, [BIN / "agent", *ros_args(params)], self.folder / f"{tag}.log",
                    self.agent_env)
        self.agents[tag] = proc
        return proc

    def wait_sim(self, timeout: float = HANG_GUARD_S) -> int:
        """Wait for grid_sim's exit code (hang guard ``timeout``)."""
        try:
            return self.sim.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"grid_sim did not finish within {timeout} s:\n"
                                 + self.sim.output()[-3000:]) from None

    def result(self) -> dict:
        """Return the result JSON grid_sim wrote."""
        return json.loads(self.result_file.read_text())

    def logs(self) -> str:
        """Return the tail of every process's output, for failure messages."""
        parts = []
        for proc in [self.sim, *self.agents.values()]:
            if proc is not None:
                parts.append(f"--- {proc.name} ---\n{proc.output()[-2000:]}")
        return "\n".join(parts)

    def close(self) -> None:
        """Stop every process this fleet started."""
        for proc in [*self.agents.values(), self.sim]:
            if proc is not None:
                proc.stop()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
