"""Helpers of the ROS runtime tests: cases on disk, a model, and a fleet of processes.

Every process a test starts runs in its own session (process group) and is killed
in :meth:`Fleet.close` (:class:`gatgs_ros.ros.launcher.FleetLauncher`'s), which the
tests call from ``finally``/``with``.  Waits have
timeouts only as hang guards; nothing asserts on timing.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Dict, List

import numpy as np

from gatgs_ros.core.episode_result import EpisodeResult
from gatgs_ros.ros.launcher import FleetLauncher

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


class Fleet(FleetLauncher):
    """The launcher with the tests' executables and hang guard (an assertion, not a hang)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, bin_dir=BIN, **kwargs)

    def wait_sim(self, timeout: float = HANG_GUARD_S) -> int:
        """Wait for grid_sim's exit code; a run past the hang guard fails the test."""
        try:
            return super().wait_sim(timeout)
        except TimeoutError as err:
            raise AssertionError(str(err)) from None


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
    got = same_paths(result["paths"])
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
    got = EpisodeResult.from_dict(result)  # the one result type both runtimes write
    assert got.paths == expected.paths, divergence(result, expected.paths)
    shared = ("case_data", "shield", "success", "message", "steps", "time_limit",
              "makespan", "flowtime", "comm_frequency", "transfers_per_agent",
              "reached", "throughput", "final_goals")
    assert {k: _field(got, k) for k in shared} == {k: _field(expected, k) for k in shared}
    assert result["transfers_per_agent"] == transfers_per_agent(expected)
    assert result["expert_steps_per_agent"] == expert_steps(expected)
    assert result["expert_guided_steps"] == [
        [t for t, step in enumerate(expected.modes) if step[i] == "expert"]
        for i in range(len(expected.paths))]
    lifelong = expected.reached is not None  # runs its horizon: exit 0 either way
    assert code == (0 if expected.success or lifelong else 1)
    assert result["lifelong"] == lifelong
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


def _field(result: EpisodeResult, name: str):
    if name == "case_data":  # the case as data (its name is the runtime's own label)
        return result.map, result.starts, result.goals
    return getattr(result, name)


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
