"""The online expert of paper section 4.6, and validation rollouts.

Every ``C`` epochs, ``n`` random training cases are rolled out with the current
policy by the real simulator (:func:`gatgs_ros.policy.simulator.simulate`:
exact engine, collision shielding, time limit 3x the expert's makespan), under
the paper's ``idle`` shield unless the config names ``pibt`` (CS-PIBT).

* A **failed** case is continued by ECBS (:func:`gatgs_ros.core.ecbs.solve_ecbs`)
  from the state where the policy got stuck: the first step from which no agent
  moves for ``stuck_steps`` steps, or the state at the time limit if the team
  never stands still that long.  The ECBS trajectory from that state (same
  goals) becomes a new training trajectory.  If ECBS cannot solve it, the case
  is counted as ``unsolved``.
* A **successful** case whose flowtime variation ``f_v`` exceeds ``r_d`` has its
  original expert trajectory added again.

The result lists the trajectories to add; the trainer turns them into samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from gatgs_ros.core import metrics
from gatgs_ros.core.arbiter import IDLE
from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.cases import Case
from gatgs_ros.core.ecbs import SearchLimits, solve_ecbs
from gatgs_ros.core.episode_settings import SimSettings
from gatgs_ros.core.metrics import pad_paths
from gatgs_ros.policy.api import Policy
from gatgs_ros.core.reference import ExpertReference
from gatgs_ros.policy.simulator import simulate

from .dataset import expert_actions

FAILED, DEVIATED = "failed", "deviated"


@dataclass
class Trajectory:
    """An expert trajectory to train on: ``paths [T+1, M, 2]``, ``actions [T, M]``."""

    map_key: int
    goals: np.ndarray
    paths: np.ndarray
    actions: np.ndarray
    why: str


@dataclass
class Report:
    """What one online-expert check found and added."""

    checked: int = 0
    succeeded: int = 0
    failed: int = 0
    deviated: int = 0
    unsolved: int = 0
    added: List[Trajectory] = field(default_factory=list)

    def to_dict(self) -> Dict[str, int]:
        """Return the counts only (JSON-able)."""
        return {"checked": self.checked, "succeeded": self.succeeded, "failed": self.failed,
                "deviated": self.deviated, "unsolved": self.unsolved,
                "added": len(self.added)}


@dataclass
class ExpertCase:
    """A case with its stored expert solution (``paths [T+1, M, 2]``)."""

    map_key: int
    case: Case
    paths: np.ndarray
    actions: np.ndarray

    def reference(self) -> ExpertReference:
        """Return the expert's makespan and flowtime (time limit and ``f_v``)."""
        cells = [[tuple(c) for c in self.paths[:, i].tolist()]
                 for i in range(self.paths.shape[1])]
        return ExpertReference(metrics.makespan(cells, self.case.goals),
                               metrics.flowtime(cells, self.case.goals), "solved")


def stuck_state(paths: Sequence[Sequence], stuck_steps: int) -> List[tuple]:
    """Return the first state no agent leaves for ``stuck_steps`` steps, else the last."""
    horizon = len(paths[0])
    states = [tuple(tuple(p[t]) for p in paths) for t in range(horizon)]
    still = 0
    for t in range(1, horizon):
        still = still + 1 if states[t] == states[t - 1] else 0
        if still >= stuck_steps:
            return list(states[t - stuck_steps])
    return list(states[-1])


def continue_with_expert(case: Case, positions: Sequence, limits: SearchLimits,
                         distances: Optional[DistanceCache] = None):
    """ECBS from ``positions`` to the case's goals: ``(paths [T+1, M, 2], actions)`` or None."""
    res = solve_ecbs(case.gmap, positions, case.goals, limits, distance_cache=distances)
    if not res.success:
        return None
    padded = pad_paths(res.paths)
    return (np.asarray(padded, dtype=np.int16).transpose(1, 0, 2),
            expert_actions(padded))


def run_check(policy: Policy, cases: Sequence[ExpertCase], cfg: Dict[str, Any],
              sim: SimSettings, distances: Optional[Dict[int, DistanceCache]] = None,
              progress: bool = False) -> Report:
    """Roll ``policy`` out on ``cases`` and collect the trajectories to add (module doc).

    ``cfg`` is the ``online_expert`` section; the rollouts run with ``sim`` under
    ``cfg["shield"]`` (default ``idle``).
    """
    from tqdm import tqdm  # noqa: PLC0415

    report = Report()
    settings = sim.with_shielding({"shield": cfg.get("shield", IDLE)})
    limits = sim.expert.within(float(cfg["expert_time_limit_s"]))
    distances = distances if distances is not None else {}
    for ec in tqdm(cases, desc="online expert", unit="case", disable=not progress,
                   leave=False):
        dist = distances.setdefault(ec.map_key, DistanceCache(ec.case.gmap))
        episode = simulate(ec.case, policy, expert=ec.reference(), distances=dist,
                           settings=settings)
        report.checked += 1
        goals = np.asarray(ec.case.goals, dtype=np.int16)
        if not episode.success:
            report.failed += 1
            state = stuck_state(episode.paths, int(cfg["stuck_steps"]))
            found = continue_with_expert(ec.case, state, limits, dist)
            if found is None:
                report.unsolved += 1
                continue
            if found[1].shape[0] == 0:
                continue
            report.added.append(Trajectory(ec.map_key, goals, found[0], found[1], FAILED))
            continue
        report.succeeded += 1
        fv = episode.flowtime_variation
        if fv is not None and fv > float(cfg["deviation_ratio"]):
            report.deviated += 1
            report.added.append(Trajectory(ec.map_key, goals, ec.paths, ec.actions, DEVIATED))
    return report


def validate(policy: Policy, cases: Sequence[ExpertCase], sim: SimSettings,
             distances: Optional[Dict[int, DistanceCache]] = None,
             progress: bool = False, shield: str = IDLE) -> Dict[str, Any]:
    """Success rate and mean ``f_v`` (over successes) of ``policy`` on ``cases``.

    The episodes run with ``sim`` under ``shield``.
    """
    from tqdm import tqdm  # noqa: PLC0415

    settings = sim.with_shielding({"shield": shield})
    distances = distances if distances is not None else {}
    ok, fvs = 0, []
    for ec in tqdm(cases, desc="validation", unit="case", disable=not progress, leave=False):
        dist = distances.setdefault(ec.map_key, DistanceCache(ec.case.gmap))
        episode = simulate(ec.case, policy, expert=ec.reference(), distances=dist,
                           settings=settings)
        if episode.success:
            ok += 1
            if episode.flowtime_variation is not None:
                fvs.append(float(episode.flowtime_variation))
    n = len(cases)
    return {"cases": n, "success": ok / n if n else 0.0,
            "flowtime_variation": float(np.mean(fvs)) if fvs else None}
