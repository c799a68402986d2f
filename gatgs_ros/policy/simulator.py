"""The in-process simulator: a thin loop over :class:`gatgs_ros.policy.api.Planner`.

Each step: the planner decides every agent's action and preference order from
the current cells (observation, selection, feature exchange, GAT, switch), the
shield of ``config/sim.yaml`` (:mod:`gatgs_ros.core.arbiter`: the paper's
``idle`` shield or CS-PIBT's ``pibt``) makes them safe, the agents move.

``policy=None`` runs the non-learned baseline ``pibt``: PIBT with every robot
preferring the moves that bring it closer to its goal (no network, no
communication), the yardstick of what learning adds.  The
episode ends when every agent is at its goal (agents stay at their goals once
there, paper section 3) or when the time limit runs out: by default
``time_limit_factor`` (3) x the ECBS expert's makespan (section 5.3), or a
fixed horizon given as ``time_limit`` (no expert solve needed then).
``soc_ratio`` is the sum of costs (flowtime) over the sum of start-goal
distances, the measure of benchmarks without an expert.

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
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Dict, List, Optional

from gatgs_ros.config import load_config
from gatgs_ros.core import metrics
from gatgs_ros.core.arbiter import BASELINE, Arbiter, ShieldSettings
from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.grid import STAY, Cell
from gatgs_ros.core.preferences import distance_preferences, uniforms
from gatgs_ros.core.reference import (
    ExpertReference, episode_time_limit, expert_reference, lower_bound)
from gatgs_ros.core.shielding import apply_actions
from gatgs_ros.core.validate import validate_paths

from .api import Planner, Policy, StepResult

BASELINE_MODE = "rule"  # the mode the baseline's robots report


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
    shield: str = "idle"
    soc_lower_bound: int = 0
    soc_ratio: Optional[float] = None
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


class BaselinePlanner:
    """The ``pibt`` baseline: distance-to-goal preferences, PIBT, nothing learned."""

    def __init__(self, gmap, goals, distances: DistanceCache, settings: ShieldSettings):
        self.gmap = gmap
        self.goals = [(int(g[0]), int(g[1])) for g in goals]
        self.fields = [distances.field(g) for g in self.goals]
        settings = replace(settings, shield="pibt")  # PIBT whatever the episode's shield
        self.arbiter = Arbiter(settings, gmap, self.goals, distances)
        self.seed = settings.rule.seed
        self.steps = 0

    def step(self, positions) -> StepResult:
        """One step of every robot (equal moves in the order of each robot's draws)."""
        prefs = [distance_preferences(f, self.gmap, p, draws=uniforms(self.seed, i, self.steps))
                 for i, (f, p) in enumerate(zip(self.fields, positions))]
        self.steps += 1
        n = len(positions)
        return StepResult(actions=self.arbiter.resolve(positions, [STAY] * n, prefs),
                          proposed=[p[0] for p in prefs], transfers=[0] * n,
                          requests=[()] * n, modes=[BASELINE_MODE] * n, preferences=prefs)


def simulate(case, policy: Optional[Policy], time_limit: Optional[int] = None,
             expert: Optional[ExpertReference] = None,
             distances: Optional[DistanceCache] = None,
             sim_config: Optional[Dict[str, Any]] = None) -> EpisodeResult:
    """Roll ``policy`` out on ``case`` (a :class:`gatgs_ros.core.cases.Case`).

    ``policy=None`` is the ``pibt`` baseline (always under the PIBT shield).
    ``time_limit`` (steps) overrides the default; otherwise ``expert`` (or a
    fresh ECBS solve) sets it.  ``distances`` may be shared between runs on the
    same map (the planner and the expert both use it).
    """
    cfg = sim_config or load_config("sim")
    settings = ShieldSettings.from_config(cfg["shielding"])
    distances = distances if distances is not None else DistanceCache(case.gmap)
    if time_limit is None:
        if expert is None:
            expert = expert_reference(case, distances)
        time_limit, source = episode_time_limit(case, expert, distances, cfg)
    else:
        source = "given"
    began = time.perf_counter()
    if policy is None:
        planner = BaselinePlanner(case.gmap, case.goals, distances, settings)
        variant, shield_name = BASELINE, "pibt"
    else:
        planner = Planner(policy, case.gmap, case.goals, distances, settings)
        variant, shield_name = policy.variant.name, settings.shield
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
    bound = lower_bound(case, distances)
    return EpisodeResult(
        case=case.name, variant=variant, success=ok, paths=paths,
        modes=modes, transfers=transfers,
        comm_frequency=int(sum(sum(t) for t in transfers)),
        makespan=metrics.makespan(paths, goals), flowtime=flow, steps=steps,
        time_limit=int(time_limit), time_limit_source=source,
        expert_makespan=None if expert is None else expert.makespan,
        expert_flowtime=None if expert is None else expert.flowtime,
        flowtime_variation=fv, wall_time=wall, shield=shield_name,
        soc_lower_bound=bound, soc_ratio=metrics.cost_ratio(flow, bound) if ok else None,
        requests=requests)
