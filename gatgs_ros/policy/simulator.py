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

import time
from typing import List, Optional

from gatgs_ros.core import metrics
from gatgs_ros.core.arbiter import BASELINE, PIBT
from gatgs_ros.core.episode_result import EpisodeResult, end_message, horizon_message
from gatgs_ros.core.episode_settings import SimSettings
from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.movingai import map_rows
from gatgs_ros.core.reference import (
    ExpertReference, episode_time_limit, expert_reference, lower_bound)
from gatgs_ros.core.shielding import apply_actions
from gatgs_ros.core.tasks import GoalTracker
from gatgs_ros.core.validate import validate_paths

from .api import Planner, Policy
from .baseline import BaselinePlanner


class _Rollout:
    """The records of one episode as it runs: paths, modes, transfers, whom each asked."""

    def __init__(self, planner, starts):
        self.planner = planner
        self.positions = [(int(p[0]), int(p[1])) for p in starts]
        self.paths = [[p] for p in self.positions]
        self.modes: List[List[str]] = []
        self.transfers: List[List[int]] = []
        self.asked: List[List[List[int]]] = []
        self.steps = 0

    def result(self, case, variant: str, shield: str, wall: float, **outcome) -> EpisodeResult:
        """Return the episode's result: the case as data, the records, and ``outcome``."""
        return EpisodeResult(
            case=case.name, variant=variant, shield=shield, paths=self.paths,
            modes=self.modes, transfers=self.transfers, asked=self.asked,
            comm_frequency=int(sum(sum(t) for t in self.transfers)),
            transfers_per_agent=[int(sum(col)) for col in zip(*self.transfers)]
            if self.transfers else [0] * len(self.paths),
            steps=self.steps, wall_time=wall, map=map_rows(case.gmap),
            starts=[p[0] for p in self.paths], **outcome)

    def step(self) -> None:
        step = self.planner.step(self.positions)
        self.positions = apply_actions(self.positions, step.actions)
        for path, cell in zip(self.paths, self.positions):
            path.append(cell)
        self.modes.append(step.modes)
        self.transfers.append(step.transfers)
        self.asked.append([list(r) for r in step.requests])
        self.steps += 1


def _planner(case, policy: Optional[Policy], goals, distances, settings):
    """Return the planner of ``policy`` (``None``: the baseline), its variant and shield."""
    if policy is None:
        return BaselinePlanner(case.gmap, goals, distances, settings), BASELINE, PIBT
    return (Planner(policy, case.gmap, goals, settings, distances), policy.variant.name,
            settings.shield)


def simulate(case, policy: Optional[Policy], time_limit: Optional[int] = None,
             expert: Optional[ExpertReference] = None,
             distances: Optional[DistanceCache] = None, *,
             settings: SimSettings) -> EpisodeResult:
    """Roll ``policy`` out on ``case`` (a :class:`gatgs_ros.core.cases.Case`).

    ``policy=None`` is the ``pibt`` baseline (always under the PIBT shield).
    ``time_limit`` (steps) overrides the default; otherwise ``expert`` (or a
    fresh ECBS solve) sets it.  ``distances`` may be shared between runs on the
    same map (the planner and the expert both use it).
    """
    distances = distances if distances is not None else DistanceCache(case.gmap)
    if time_limit is None:
        if expert is None:
            expert = expert_reference(case, settings.expert, distances)
        time_limit, source = episode_time_limit(case, expert, distances, settings.time_limit)
    else:
        source = "given"
    began = time.perf_counter()
    planner, variant, shield_name = _planner(case, policy, case.goals, distances,
                                             settings.shielding)
    goals = list(case.goals)
    run = _Rollout(planner, case.starts)
    while run.steps < time_limit and run.positions != goals:
        run.step()
    wall = time.perf_counter() - began
    paths = run.paths
    if settings.validate:
        validate_paths(case.gmap, paths, case.starts)
    ok = run.positions == goals
    flow = metrics.flowtime(paths, goals)
    fv = None
    if ok and expert is not None and expert.flowtime is not None:
        fv = metrics.flowtime_variation(flow, expert.flowtime)
    bound = lower_bound(case, distances)
    return run.result(
        case, variant, shield_name, wall, goals=goals, success=ok,
        message=end_message(ok, time_limit),
        makespan=metrics.makespan(paths, goals), flowtime=flow,
        time_limit=int(time_limit), time_limit_source=source,
        expert_makespan=None if expert is None else expert.makespan,
        expert_flowtime=None if expert is None else expert.flowtime,
        flowtime_variation=fv, soc_lower_bound=bound,
        soc_ratio=metrics.cost_ratio(flow, bound) if ok else None)


def simulate_lifelong(case, policy: Optional[Policy], tasks, horizon: int,
                      distances: Optional[DistanceCache] = None, *,
                      settings: SimSettings) -> EpisodeResult:
    """Roll ``policy`` out for ``horizon`` steps, handing out goals from ``tasks``.

    ``tasks`` is a :class:`gatgs_ros.core.tasks.TaskList` or ``TaskStream`` (its
    first goals replace the case's).  A robot on its goal at the end of a step
    (or at step 0) has reached it: the step is recorded in ``reached`` and it
    takes its next goal before the next step (:meth:`Planner.set_goal`).  With
    no goal left it stays and yields.  ``throughput`` is goals reached over the
    horizon; ``success`` means every goal of a task file was reached (never, for
    an endless stream); ``makespan``/``flowtime`` are the step of the last goal
    reached and the sum of each robot's.
    """
    if horizon <= 0:
        raise ValueError(f"a lifelong episode needs a positive horizon, got {horizon}")
    distances = distances if distances is not None else DistanceCache(case.gmap)
    began = time.perf_counter()
    tracker = GoalTracker(tasks)
    planner, variant, shield_name = _planner(case, policy, list(tracker.goals), distances,
                                             settings.shielding)
    run = _Rollout(planner, case.starts)

    def arrivals():
        for i, goal in tracker.arrivals(run.positions, run.steps):
            planner.set_goal(i, goal, run.positions[i])

    arrivals()
    while run.steps < horizon:
        run.step()
        arrivals()
    wall = time.perf_counter() - began
    if settings.validate:
        validate_paths(case.gmap, run.paths, case.starts)
    makespan, flowtime = tracker.costs()
    reached = sum(len(r) for r in tracker.reached)
    return run.result(
        case, variant, shield_name, wall, goals=list(case.goals), success=tracker.finished,
        message=horizon_message(reached, horizon),
        makespan=makespan, flowtime=flowtime,
        time_limit=int(horizon), time_limit_source="given", expert_makespan=None,
        expert_flowtime=None, flowtime_variation=None, **tracker.summary(horizon))
