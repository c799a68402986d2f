"""The paper's solution metrics (section 5.2) under one written-down cost convention.

Convention, used by the experts, the simulator and the evaluation alike:

* ``paths[i][t]`` is agent ``i``'s cell at time ``t``; shorter paths are padded
  with their last cell, so all paths span the same horizon ``T = max len - 1``
  steps (agents wait where their path ends).
* The **arrival step** of an agent is the first time ``t`` from which it stays at
  its goal for the rest of the (padded) paths: 0 if it starts there and never
  leaves.  Passing through the goal and leaving again does not count; waiting
  at the goal after arriving costs nothing.
* An agent not at its goal at the end has **not arrived** (``None``).  In
  ``makespan`` and ``flowtime`` it costs the horizon ``T``, the number of steps
  of its padded path, as if it were still travelling when the episode stopped.
* **makespan** is the largest arrival step, **flowtime** (the paper's ``E_p``,
  also the sum of costs of MAPF) the sum of arrival steps.  ``success`` means
  every agent arrived; whether the paths are collision-free is
  :mod:`gatgs_ros.core.validate`'s question, not this module's.

Timing tables (the benches, grid_sim's step walls) report :func:`percentile`, the
one nearest-rank rule of the project.
"""

from __future__ import annotations

import math
from typing import List, Optional, Sequence

from .grid import Cell


def pad_paths(paths: Sequence[Sequence[Cell]], length: Optional[int] = None) -> List[List[Cell]]:
    """Return copies of ``paths`` padded with their last cell to ``length`` (default: longest)."""
    longest = max((len(p) for p in paths), default=0)
    if length is None:
        length = longest
    if length < longest:
        raise ValueError(f"cannot pad paths of {longest} cells to {length}")
    padded = []
    for agent, path in enumerate(paths):
        if not path:
            raise ValueError(f"the path of agent {agent} is empty")
        path = [tuple(cell) for cell in path]
        padded.append(path + [path[-1]] * (length - len(path)))
    return padded


def _horizon(paths) -> int:
    return max((len(p) for p in paths), default=1) - 1


def arrival_steps(paths: Sequence[Sequence[Cell]], goals: Sequence[Cell]) -> List[Optional[int]]:
    """Return each agent's arrival step, ``None`` for an agent not at its goal at the end."""
    if len(paths) != len(goals):
        raise ValueError(f"{len(paths)} paths but {len(goals)} goals")
    steps = []
    for agent, (path, goal) in enumerate(zip(paths, goals)):
        if not path:
            raise ValueError(f"the path of agent {agent} is empty")
        goal = tuple(goal)
        if tuple(path[-1]) != goal:
            steps.append(None)
            continue
        t = len(path) - 1
        while t > 0 and tuple(path[t - 1]) == goal:
            t -= 1
        steps.append(t)
    return steps


def _costs(paths, goals) -> List[int]:
    horizon = _horizon(paths)
    return [horizon if s is None else s for s in arrival_steps(paths, goals)]


def makespan(paths: Sequence[Sequence[Cell]], goals: Sequence[Cell]) -> int:
    """Largest arrival step (an agent that has not arrived counts the horizon)."""
    return max(_costs(paths, goals), default=0)


def flowtime(paths: Sequence[Sequence[Cell]], goals: Sequence[Cell]) -> int:
    """Sum of arrival steps (an agent that has not arrived counts the horizon)."""
    return sum(_costs(paths, goals))


def success(paths: Sequence[Sequence[Cell]], goals: Sequence[Cell]) -> bool:
    """Whether every agent ends at its goal."""
    return all(step is not None for step in arrival_steps(paths, goals))


def flowtime_variation(flowtime: float, expert_flowtime: float) -> float:
    """Return the paper's ``f_v = (E - E*) / E*``: 0 when both are 0, inf when only ``E*`` is."""
    if expert_flowtime < 0 or flowtime < 0:
        raise ValueError("flowtimes are never negative")
    if expert_flowtime == 0:
        return 0.0 if flowtime == 0 else float("inf")
    return (flowtime - expert_flowtime) / expert_flowtime


def throughput(reached: Sequence[Sequence], horizon: int) -> float:
    """Goals reached per step of a lifelong episode (``reached[i]``: robot i's goals)."""
    if horizon <= 0:
        raise ValueError("the horizon is a positive number of steps")
    return sum(len(r) for r in reached) / horizon


def cost_ratio(sum_of_costs: float, lower_bound: float) -> float:
    """Return sum of costs over its lower bound, the sum of start-goal distances (>= 1)."""
    if lower_bound < 0 or sum_of_costs < 0:
        raise ValueError("costs are never negative")
    if lower_bound == 0:
        return 1.0 if sum_of_costs == 0 else float("inf")
    return sum_of_costs / lower_bound


def trim_paths(paths: Sequence[Sequence[Cell]], goals: Sequence[Cell]) -> List[List[Cell]]:
    """Return copies of ``paths`` ending at each arrival step (trailing goal waits dropped).

    Paths of agents that have not arrived are returned unchanged.
    """
    trimmed = []
    for path, step in zip(paths, arrival_steps(paths, goals)):
        path = [tuple(cell) for cell in path]
        trimmed.append(path if step is None else path[:step + 1])
    return trimmed


def percentile(values: Sequence[float], fraction: float) -> Optional[float]:
    """Return the nearest-rank percentile: the ``ceil(n * fraction)``-th smallest value.

    ``fraction`` is in (0, 1] (0.95 for p95); ``None`` for no values.  This is
    numpy's ``quantile(..., method="inverted_cdf")``: always one of the values.
    """
    if not 0 < fraction <= 1:
        raise ValueError(f"percentile fraction must be in (0, 1], got {fraction}")
    ordered = sorted(values)
    if not ordered:
        return None
    return ordered[max(1, math.ceil(len(ordered) * fraction)) - 1]
