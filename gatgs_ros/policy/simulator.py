"""The in-process simulator: a thin loop over :class:`gatgs_ros.policy.api.Planner`.

Each step: the planner decides every agent's action from the current cells
(observation, selection, feature exchange, GAT, switch), collision shielding
(:mod:`gatgs_ros.core.shielding`) makes them safe, the agents move.  The
episode ends when every agent is at its goal (agents stay at their goals once
there, paper section 3) or when the time limit runs out: by default
``time_limit_factor`` (3) x the ECBS expert's makespan (section 5.3).

**Communication.**  ``transfers[t][i]`` counts the features agent ``i``
received at step ``t`` (one per ``j`` in ``S_i``; the GNN's ``K`` rounds count
``K`` each).  The communication frequency ``c_f`` of an episode is the sum over
all steps and agents.

Deterministic: the same case, weights and config give the same result (the
policy's arithmetic is exact, every tie-break is fixed).  ``wall_time`` covers
the rollout only, not the expert solve that sets the limit.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Dict, List, Optional

from gatgs_ros.config import load_config
from gatgs_ros.core import metrics
from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.grid import Cell
from gatgs_ros.core.reference import ExpertReference, episode_time_limit, expert_reference
from gatgs_ros.core.shielding import apply_actions
from gatgs_ros.core.validate import validate_paths

from .api import Planner, Policy


@dataclass
class EpisodeResult:
    """One episode: outcome, trajectories, modes and communication."""

    case: str
    variant: str
    success: bool
    paths: List[List[Cell]]
    modes: List[List[str]]
    transfers: List[List[int]]
    comm_frequency: int
    makespan: int
    flowtime: int
    steps: int
    time_limit: int
    time_limit_source: str
    expert_makespan: Optional[int]
    expert_flowtime: Optional[int]
    flowtime_variation: Optional[float]
    wall_time: float
    requests: List[List[List[int]]] = field(default_factory=list, repr=False)

    def to_dict(self, requests: bool = False) -> Dict[str, Any]:
        """JSON-able dict; cells as ``[row, col]`` (``requests`` only if asked: it is large)."""
        out = asdict(self)
        out["paths"] = [[list(c) for c in p] for p in self.paths]
        if not requests:
            out.pop("requests")
        return out

    def to_json(self, requests: bool = False) -> str:
        """One JSON line."""
        return json.dumps(self.to_dict(requests), separators=(",", ":"))


def simulate(case, policy: Policy, time_limit: Optional[int] = None,
             expert: Optional[ExpertReference] = None,
             distances: Optional[DistanceCache] = None,
             sim_config: Optional[Dict[str, Any]] = None) -> EpisodeResult:
    """Roll ``policy`` out on ``case`` (a :class:`gatgs_ros.core.cases.Case`).

    ``time_limit`` (steps) overrides the default; otherwise ``expert`` (or a
    fresh ECBS solve) sets it.  ``distances`` may be shared between runs on the
    same map (the planner and the expert both use it).
    """
    cfg = sim_config or load_config("sim")
    distances = distances if distances is not None else DistanceCache(case.gmap)
    if time_limit is None:
        if expert is None:
            expert = expert_reference(case, distances)
        time_limit, source = episode_time_limit(case, expert, distances, cfg)
    else:
        source = "given"
    began = time.perf_counter()
    planner = Planner(policy, case.gmap, case.goals, distances,
                      cfg["shielding"]["vertex_tie"])
    goals = list(case.goals)
    positions = list(case.starts)
    paths = [[p] for p in positions]
    modes: List[List[str]] = []
    transfers: List[List[int]] = []
    requests: List[List[List[int]]] = []
    steps = 0
    while steps < time_limit and positions != goals:
        step = planner.step(positions)
        positions = apply_actions(positions, step.actions)
        for path, cell in zip(paths, positions):
            path.append(cell)
        modes.append(step.modes)
        transfers.append(step.transfers)
        requests.append([list(r) for r in step.requests])
        steps += 1
    wall = time.perf_counter() - began
    if cfg.get("validate", True):
        validate_paths(case.gmap, paths, case.starts)
    ok = positions == goals
    flow = metrics.flowtime(paths, goals)
    fv = None
    if ok and expert is not None and expert.flowtime is not None:
        fv = metrics.flowtime_variation(flow, expert.flowtime)
    return EpisodeResult(
        case=case.name, variant=policy.variant.name, success=ok, paths=paths,
        modes=modes, transfers=transfers,
        comm_frequency=int(sum(sum(t) for t in transfers)),
        makespan=metrics.makespan(paths, goals), flowtime=flow, steps=steps,
        time_limit=int(time_limit), time_limit_source=source,
        expert_makespan=None if expert is None else expert.makespan,
        expert_flowtime=None if expert is None else expert.flowtime,
        flowtime_variation=fv, wall_time=wall, requests=requests)
