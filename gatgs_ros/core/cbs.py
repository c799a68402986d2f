"""Plain CBS: an optimal solver to check ECBS's bound against, kept independent of it.

Conflict-Based Search (Sharon et al. 2015) with best-first search on the sum of
costs and optimal space-time A* at the low level.  It shares no search code
with :mod:`gatgs_ros.core.ecbs`: conflicts come from the validator, states are
plain ``(cell, t)`` tuples, constraints plain sets.  That makes it slow, and
fit only for the small cases the tests and the benchmark give it, but an
error in ECBS cannot hide behind the same error here.  (PyPI holds no
maintained MAPF solver that installs here: its CBS packages are unmaintained
or solve the anonymous variant.)
"""

from __future__ import annotations

import heapq
import time
from itertools import count
from typing import Dict, List, Optional, Sequence, Tuple

from .astar import DistanceCache
from .ecbs import (
    SearchLimits, SearchTimeout, SolveResult, check_instance, unreachable_agent)
from .grid import Cell, GridMap
from .metrics import pad_paths
from .validate import first_violation

# A constraint forbids one agent a cell at a time, ("vertex", cell, t), or a
# move arriving at a time, ("edge", from_cell, to_cell, t).
Constraint = Tuple


def _space_time_astar(gmap: GridMap, start: Cell, goal: Cell, field, constraints,
                      deadline: float, check_every: int) -> Optional[List[Cell]]:
    """Shortest path from ``start`` that ends resting at ``goal`` and obeys ``constraints``."""
    vertex = {(c[1], c[2]) for c in constraints if c[0] == "vertex"}
    edge = {(c[1], c[2], c[3]) for c in constraints if c[0] == "edge"}
    # Resting at the goal from time t on must not meet a vertex constraint there.
    min_arrival = 1 + max((t for cell, t in vertex if cell == goal), default=-1)

    def h(cell, t):
        return max(int(field[cell]), min_arrival - t)

    tie = count()
    open_heap = [(h(start, 0), 0, next(tie), start, None)]
    parents: Dict[Tuple[Cell, int], Optional[Tuple[Cell, int]]] = {}
    while open_heap:
        if next(tie) % check_every == 0 and time.perf_counter() > deadline:
            raise SearchTimeout()
        _, t, _, cell, parent = heapq.heappop(open_heap)
        if (cell, t) in parents:
            continue
        parents[(cell, t)] = parent
        if cell == goal and t >= min_arrival:
            path, state = [], (cell, t)
            while state is not None:
                path.append(state[0])
                state = parents[state]
            return path[::-1]
        for nxt in list(gmap.neighbours(cell)) + [cell]:
            if (nxt, t + 1) in parents or (nxt, t + 1) in vertex:
                continue
            if (cell, nxt, t + 1) in edge:
                continue
            heapq.heappush(open_heap, (t + 1 + h(nxt, t + 1), t + 1, next(tie), nxt,
                                       (cell, t)))
    return None


def solve_cbs(gmap: GridMap, starts: Sequence[Cell], goals: Sequence[Cell], limits: SearchLimits,
              distance_cache: Optional[DistanceCache] = None) -> SolveResult:
    """Solve optimally (minimum sum of costs) with plain CBS, within ``limits``.

    Inputs and result follow :func:`gatgs_ros.core.ecbs.solve_ecbs`; on success
    ``lower_bound == sum_of_costs``, the optimum.
    """
    began = time.perf_counter()
    node_limit, check_every = limits.node_limit, limits.clock_check_every
    deadline = began + limits.time_limit_s
    starts, goals = check_instance(gmap, starts, goals)
    cache = distance_cache or DistanceCache(gmap)

    def result(success, reason, paths=None, soc=None, lb=None, expanded=0):
        return SolveResult(success, paths, reason, soc, lb, expanded,
                           time.perf_counter() - began)

    if unreachable_agent(cache, starts, goals) is not None:
        return result(False, "infeasible")
    fields = [cache.field(goal) for goal in goals]

    def plan(agent, constraints):
        return _space_time_astar(gmap, starts[agent], goals[agent], fields[agent],
                                 constraints, deadline, check_every)

    tie = count()
    root_paths = [plan(a, ()) for a in range(len(starts))]
    root_cost = sum(len(p) - 1 for p in root_paths)
    # A node: (sum of costs, tie, per-agent constraint tuples, paths).
    open_heap = [(root_cost, next(tie), [()] * len(starts), root_paths)]
    expanded, lower_bound = 0, root_cost
    try:
        while open_heap:
            cost, _, constraints, paths = heapq.heappop(open_heap)
            lower_bound = cost
            violation = first_violation(gmap, paths)
            if violation is None:
                return result(True, "solved", paths, cost, cost, expanded)
            if expanded >= node_limit:
                return result(False, "node_limit", lb=lower_bound, expanded=expanded)
            if time.perf_counter() > deadline:
                raise SearchTimeout()
            expanded += 1
            t, a, b = violation.time, violation.agent, violation.other
            if violation.kind == "vertex":
                new = ((a, ("vertex", violation.cell, t)), (b, ("vertex", violation.cell, t)))
            else:
                padded = pad_paths(paths)
                new = ((a, ("edge", padded[a][t - 1], padded[a][t], t)),
                       (b, ("edge", padded[b][t - 1], padded[b][t], t)))
            for agent, constraint in new:
                child_constraints = list(constraints)
                child_constraints[agent] = constraints[agent] + (constraint,)
                path = plan(agent, child_constraints[agent])
                if path is None:
                    continue
                child_paths = list(paths)
                child_paths[agent] = path
                child_cost = cost - (len(paths[agent]) - 1) + (len(path) - 1)
                heapq.heappush(open_heap, (child_cost, next(tie), child_constraints, child_paths))
    except SearchTimeout:
        return result(False, "time_limit", lb=lower_bound, expanded=expanded)
    return result(False, "infeasible", lb=lower_bound, expanded=expanded)
