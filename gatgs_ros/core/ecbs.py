"""ECBS, the paper's expert: bounded-suboptimal multi-agent paths by focal search.

Enhanced Conflict-Based Search (Barer et al. 2014) runs focal search at both
levels.  The high level grows a constraint tree and picks, among nodes whose sum
of costs is within ``w`` of the smallest lower bound, the one with the fewest
conflicts.  The low level plans one agent in space-time with focal A*: among
states with ``f <= w * f_min`` it prefers the fewest conflicts with the other
agents' current paths.  So the solution's sum of costs is at most ``w`` times
the optimum, and ``SolveResult.lower_bound`` certifies it.

Costs follow :mod:`gatgs_ros.core.metrics`: an agent's cost is its arrival step
and it waits at its goal forever after.  Returned paths are trimmed to the
arrival step.  A vertex constraint on an agent's goal at time ``t`` makes it
arrive after ``t`` (it may have to step aside and come back).

Written by hand for speed in pure Python: cells are flat ints ``row * width +
col``, space-time keys ``t * cells + v``, constraints are parent-linked through
the tree (no per-node copies), and the conflict-avoidance tables are built from
per-path dicts cached once per path.  Starts may sit on other agents' goals,
which is what solving from a mid-episode state needs.
"""

from __future__ import annotations

import heapq
import time
from bisect import bisect_right
from dataclasses import dataclass, replace
from itertools import repeat
from typing import List, Optional, Sequence

from .astar import UNREACHABLE, DistanceCache
from .grid import DELTAS, MOVE_ACTIONS, Cell, GridMap
from .validate import first_violation

VERTEX, EDGE = 0, 1
# Slack for comparing integer costs with the float bound ``w * lower bound``.
_BOUND_EPS = 1e-9


@dataclass
class SolveResult:
    """Outcome of one solver run.

    ``reason`` is ``"solved"``, ``"time_limit"``, ``"node_limit"`` or
    ``"infeasible"``.  ``paths`` (trimmed, one list of cells per agent) and
    ``sum_of_costs`` are set only on success; ``lower_bound`` is the best proven
    lower bound on the optimal sum of costs when the search stopped;
    ``expanded`` counts high-level nodes.
    """

    success: bool
    paths: Optional[List[List[Cell]]]
    reason: str
    sum_of_costs: Optional[int]
    lower_bound: Optional[int]
    expanded: int
    wall_time: float


class SearchTimeout(Exception):
    """Raised inside a search when its wall-clock deadline has passed."""


@dataclass(frozen=True)
class SearchLimits:
    """The bounds of one ECBS or CBS solve (``config/expert.yaml``'s ``ecbs``/``cbs``).

    ``w`` is ECBS's suboptimality bound (sum of costs <= ``w`` x optimum; CBS
    ignores it); ``clock_check_every`` is how many low-level expansions pass
    between two looks at the clock.
    """

    time_limit_s: float
    node_limit: int
    clock_check_every: int
    w: float = 1.0

    def __post_init__(self):
        if self.w < 1.0:
            raise ValueError(f"suboptimality bound w must be >= 1, got {self.w}")
        if self.time_limit_s <= 0 or self.node_limit < 1 or self.clock_check_every < 1:
            raise ValueError(f"search limits must be positive: {self}")

    def within(self, time_limit_s: Optional[float]) -> "SearchLimits":
        """Return these limits with the budget ``time_limit_s`` seconds (``None``: unchanged)."""
        return self if time_limit_s is None else replace(self, time_limit_s=float(time_limit_s))


def check_instance(gmap: GridMap, starts: Sequence[Cell], goals: Sequence[Cell]):
    """Normalise ``starts``/``goals`` to int tuples; ``ValueError`` if not a MAPF instance.

    Starts and goals must be free and distinct among themselves; a start may
    equal any goal.
    """
    starts = [(int(c[0]), int(c[1])) for c in starts]
    goals = [(int(c[0]), int(c[1])) for c in goals]
    if len(starts) != len(goals):
        raise ValueError(f"{len(starts)} starts but {len(goals)} goals")
    for kind, cells in (("start", starts), ("goal", goals)):
        for agent, cell in enumerate(cells):
            if not gmap.is_free(cell):
                raise ValueError(f"{kind} {cell} of agent {agent} is not a free cell")
        if len(set(cells)) != len(cells):
            raise ValueError(f"{kind}s are not distinct")
    return starts, goals


def unreachable_agent(cache: DistanceCache, starts, goals) -> Optional[int]:
    """Return the first agent whose goal cannot be reached from its start, if any."""
    for agent, (start, goal) in enumerate(zip(starts, goals)):
        if cache.distance(start, goal) == UNREACHABLE:
            return agent
    return None


class _Path:
    """One agent's planned path with its space-time keys, computed once."""

    __slots__ = ("cells", "arrival", "goal", "vertices", "moves")

    def __init__(self, agent: int, cells: List[int], ncell: int):
        self.cells = cells
        self.arrival = len(cells) - 1
        self.goal = cells[-1]
        # Cells before arrival; from then on the agent rests at ``goal``.
        self.vertices = dict(zip(
            [t * ncell + v for t, v in enumerate(cells[:-1])], repeat(agent)))
        self.moves = dict(zip(
            [((t + 1) * ncell + u) * ncell + v
             for t, (u, v) in enumerate(zip(cells, cells[1:])) if u != v],
            repeat(agent)))

    def at(self, t: int) -> int:
        return self.cells[t] if t <= self.arrival else self.goal


class _Table:
    """Where the other agents are: the conflict-avoidance table of one replanning."""

    __slots__ = ("vertices", "moves", "rest", "horizon", "others")

    def __init__(self, paths: Sequence[Optional[_Path]], skip: int):
        self.vertices = {}
        self.moves = {}
        self.rest = {}
        self.horizon = 0
        self.others = []
        for agent, path in enumerate(paths):
            if agent == skip or path is None:
                continue
            self.others.append((agent, path))
            self.vertices.update(path.vertices)
            self.moves.update(path.moves)
            self.rest[path.goal] = path.arrival
            if path.arrival > self.horizon:
                self.horizon = path.arrival

    def conflicts_of(self, agent: int, path: _Path, ncell: int) -> list:
        """Every conflict between ``path`` of ``agent`` and the tabled agents.

        The tables only flag candidate times; each flag is resolved exactly
        against the other paths, so no conflict is lost when two tabled agents
        share a key.
        """
        found = []
        vertices, moves, rest, others = self.vertices, self.moves, self.rest, self.others
        cells = path.cells
        for t, v in enumerate(cells):
            r = rest.get(v)
            if t * ncell + v in vertices or (r is not None and t >= r):
                for other, p in others:
                    if p.at(t) == v:
                        found.append(_conflict(t, VERTEX, agent, other, v, -1))
        for t in range(path.arrival + 1, self.horizon + 1):
            if t * ncell + path.goal in vertices:
                for other, p in others:
                    if p.at(t) == path.goal:
                        found.append(_conflict(t, VERTEX, agent, other, path.goal, -1))
        for t in range(1, len(cells)):
            u, v = cells[t - 1], cells[t]
            if u != v and (t * ncell + v) * ncell + u in moves:
                for other, p in others:
                    if t <= p.arrival and p.cells[t - 1] == v and p.cells[t] == u:
                        found.append(_conflict(t, EDGE, agent, other, u, v))
        return found


def _conflict(t, kind, a, b, u, v):
    """Build the conflict ``(t, kind, i, j, u, v)`` with ``i < j``; on an edge ``i`` moves u->v."""
    if a < b:
        return (t, kind, a, b, u, v)
    return (t, kind, b, a, v if kind == EDGE else u, u if kind == EDGE else v)


class _Grid:
    """Flat-int successor lists of a map: the moves in action order, then waiting."""

    def __init__(self, gmap: GridMap):
        height, width = gmap.height, gmap.width
        self.width = width
        self.ncell = height * width
        free = (gmap.grid == 0).tolist()
        deltas = [DELTAS[a] for a in MOVE_ACTIONS]
        self.succ = [()] * self.ncell
        for r in range(height):
            for c in range(width):
                if free[r][c]:
                    self.succ[r * width + c] = tuple(
                        [(r + dr) * width + c + dc for dr, dc in deltas
                         if 0 <= r + dr < height and 0 <= c + dc < width
                         and free[r + dr][c + dc]]
                        + [r * width + c])

    def flat(self, cell: Cell) -> int:
        return cell[0] * self.width + cell[1]

    def cell(self, v: int) -> Cell:
        return divmod(v, self.width)


class _Clock:
    """Deadline checks spaced by a number of expansions (the clock is not free)."""

    def __init__(self, deadline: float, every: int):
        self.deadline = deadline
        self.every = every

    def check(self):
        if time.perf_counter() > self.deadline:
            raise SearchTimeout()


def focal_astar(grid: _Grid, start: int, goal: int, h: List[int], vcons, econs,
                min_arrival: int, table: _Table, w: float, clock: _Clock):
    """Focal A* in space-time for one agent: ``(cells, f_min)`` or ``None``.

    ``vcons`` holds forbidden keys ``t * ncell + v``, ``econs`` forbidden moves
    ``(t * ncell + u) * ncell + v`` (u->v arriving at ``t``).  The agent may
    stop at ``goal`` only at ``t >= min_arrival``.  Focal order: conflicts with
    ``table``, then ``f``, then deeper first, then generation order.
    """
    ncell, succ = grid.ncell, grid.succ
    vertices, moves, rest = table.vertices, table.moves, table.rest
    heappush, heappop = heapq.heappush, heapq.heappop
    # Times after arrival at which another agent passes our goal: each one is a
    # conflict the agent would cause by resting there.
    goal_visits = [t for t in range(table.horizon + 1) if t * ncell + goal in vertices]
    f0 = max(h[start], min_arrival)
    nodes = [(start, 0, -1)]          # (cell, time, parent index)
    best = {start: 0}                 # least conflicts per open key (terminal: -1 - key)
    counts = {f0: 1}                  # open keys per f, for f_min
    buckets = {}                      # f -> entries above the focal bound
    focal = [(0, f0, 0, 0)]           # (conflicts, f, -t, node index)
    terminal = set()
    if start == goal and min_arrival == 0:
        nodes.append((start, 0, 0))
        terminal.add(1)
        best[-1 - start] = len(goal_visits) - bisect_right(goal_visits, 0)
        counts[f0] += 1
        heappush(focal, (best[-1 - start], f0, 0, 1))
    closed = set()
    f_min, f_max = f0, f0
    bound = int(w * f_min + _BOUND_EPS)
    expansions = 0
    every = clock.every
    while focal:
        conf, f, _, idx = heappop(focal)
        if idx in terminal:
            cells = []
            idx = nodes[idx][2]
            while idx >= 0:
                v, _, idx = nodes[idx]
                cells.append(v)
            cells.reverse()
            while len(cells) > 1 and cells[-2] == goal:
                cells.pop()
            return cells, f_min
        v, t, _ = nodes[idx]
        key = t * ncell + v
        if key in closed:
            continue
        closed.add(key)
        counts[f] -= 1
        expansions += 1
        if expansions % every == 0:
            clock.check()
        nt = t + 1
        base = nt * ncell
        wait_gap = min_arrival - nt
        for u in succ[v]:
            nkey = base + u
            if nkey in vcons or nkey in closed:
                continue
            if u != v and econs and (base + v) * ncell + u in econs:
                continue
            hu = h[u]
            nf = nt + (hu if hu > wait_gap else wait_gap)
            nc = conf
            if nkey in vertices:
                nc += 1
            r = rest.get(u)
            if r is not None and nt >= r:
                nc += 1
            if u != v and nkey * ncell + v in moves:
                nc += 1
            old = best.get(nkey)
            if old is not None and old <= nc:
                continue
            best[nkey] = nc
            if old is None:
                counts[nf] = counts.get(nf, 0) + 1
                if nf > f_max:
                    f_max = nf
            child = len(nodes)
            nodes.append((u, nt, idx))
            entry = (nc, nf, -nt, child)
            if nf <= bound:
                heappush(focal, entry)
            else:
                buckets.setdefault(nf, []).append(entry)
            if u == goal and nt >= min_arrival:
                tc = nc + len(goal_visits) - bisect_right(goal_visits, nt)
                tkey = -1 - nkey
                old = best.get(tkey)
                if old is None or tc < old:
                    best[tkey] = tc
                    if old is None:
                        counts[nf] = counts.get(nf, 0) + 1
                    stop = len(nodes)
                    nodes.append((u, nt, child))
                    terminal.add(stop)
                    entry = (tc, nf, -nt, stop)
                    if nf <= bound:
                        heappush(focal, entry)
                    else:
                        buckets.setdefault(nf, []).append(entry)
        # Only now, with the successors counted, may f_min move up (and the
        # focal bound with it).
        if f == f_min and counts[f] == 0:
            while f_min <= f_max and not counts.get(f_min):
                f_min += 1
            new_bound = int(w * f_min + _BOUND_EPS)
            for g in range(bound + 1, new_bound + 1):
                for entry in buckets.pop(g, ()):
                    heappush(focal, entry)
            bound = new_bound
    return None


class _Node:
    """A constraint-tree node; its constraints are found by walking ``parent``."""

    __slots__ = ("parent", "constraint", "paths", "lbs", "cost", "lb", "conflicts", "pairs",
                 "seq")


def _constraints_for(node: Optional[_Node], extra, agent: int, goal: int, ncell: int):
    """Vertex keys, edge keys and earliest final arrival of ``agent``.

    The constraints are ``extra`` (the one a new child adds) and those on the
    path from ``node`` up to the root.
    """
    vcons, econs = set(), set()
    min_arrival = 0
    con = extra
    while True:
        if con is not None and con[0] == agent:
            _, kind, t, u, v = con
            if kind == VERTEX:
                vcons.add(t * ncell + u)
                if u == goal and t + 1 > min_arrival:
                    min_arrival = t + 1
            else:
                econs.add((t * ncell + u) * ncell + v)
        if node is None:
            return vcons, econs, min_arrival
        con = node.constraint
        node = node.parent


class _Ecbs:
    """One ECBS run over fixed starts and goals."""

    def __init__(self, gmap, starts, goals, w, cache, clock):
        self.grid = _Grid(gmap)
        self.starts = [self.grid.flat(c) for c in starts]
        self.goals = [self.grid.flat(c) for c in goals]
        self.h = [cache.field(g).ravel().tolist() for g in goals]
        self.w = w
        self.clock = clock
        self.seq = 0

    def plan(self, agent, node, extra, paths):
        """Replan ``agent`` under ``node``'s constraints plus ``extra``, avoiding ``paths``."""
        ncell = self.grid.ncell
        goal = self.goals[agent]
        vcons, econs, min_arrival = _constraints_for(node, extra, agent, goal, ncell)
        table = _Table(paths, agent)
        found = focal_astar(self.grid, self.starts[agent], goal, self.h[agent], vcons, econs,
                            min_arrival, table, self.w, self.clock)
        if found is None:
            return None
        cells, lb = found
        path = _Path(agent, cells, ncell)
        return path, lb, table.conflicts_of(agent, path, ncell)

    def _new_node(self, parent, constraint, paths, lbs, conflicts):
        node = _Node()
        node.parent, node.constraint = parent, constraint
        node.paths, node.lbs, node.conflicts = paths, lbs, conflicts
        node.cost = sum(p.arrival for p in paths)
        node.lb = sum(lbs)
        node.pairs = len({(c[2], c[3]) for c in conflicts})
        node.seq = self.seq
        self.seq += 1
        return node

    def root(self):
        """Plan the agents one by one, each avoiding those already planned."""
        n = len(self.starts)
        paths: List[Optional[_Path]] = [None] * n
        lbs, conflicts = [0] * n, []
        for agent in range(n):
            path, lbs[agent], new = self.plan(agent, None, None, paths)
            paths[agent] = path
            conflicts.extend(new)
        return self._new_node(None, None, paths, lbs, conflicts)

    def children(self, node):
        """Split ``node`` on its earliest conflict: one child per agent involved."""
        t, kind, a, b, u, v = min(node.conflicts)
        if kind == VERTEX:
            constraints = ((a, VERTEX, t, u, -1), (b, VERTEX, t, u, -1))
        else:
            constraints = ((a, EDGE, t, u, v), (b, EDGE, t, v, u))
        for constraint in constraints:
            agent = constraint[0]
            found = self.plan(agent, node, constraint, node.paths)
            if found is None:
                continue
            path, lb, new = found
            paths = list(node.paths)
            paths[agent] = path
            lbs = list(node.lbs)
            lbs[agent] = max(lb, lbs[agent])
            kept = [c for c in node.conflicts if c[2] != agent and c[3] != agent]
            yield self._new_node(node, constraint, paths, lbs, kept + new)

    def expand(self, node, bound):
        """Return the nodes to open after ``node``: its children, or it with a better path.

        Bypass (Boyarski et al. 2015): a child within the focal bound with fewer
        conflicting pairs, whose new path is within ``w`` of the parent's lower
        bound for that agent, replaces the parent's path instead of splitting.
        """
        children = list(self.children(node))
        for child in children:
            agent = child.constraint[0]
            if (child.pairs < node.pairs and child.cost <= bound
                    and child.paths[agent].arrival <= self.w * node.lbs[agent] + _BOUND_EPS):
                return [self._new_node(node.parent, node.constraint, child.paths, node.lbs,
                                       child.conflicts)]
        return children


class _OpenList:
    """The high level's open list with its focal list.

    Every open node is in ``by_lb`` (lazily cleaned through ``closed``) and in
    exactly one of ``focal`` (cost within ``w`` times the smallest lower bound,
    ordered by conflicting pairs) or ``pending``.  The smallest lower bound
    never decreases (a child's bound is at least its parent's), so a node once
    in focal stays eligible; and every node's cost is within ``w`` of its own
    lower bound, so focal is never empty while nodes are open.
    """

    def __init__(self, w: float):
        self.w = w
        self.by_lb, self.focal, self.pending = [], [], []
        self.closed = set()
        self.bound = 0.0

    def __len__(self):
        return len(self.by_lb) - len(self.closed)

    def push(self, node: _Node):
        heapq.heappush(self.by_lb, (node.lb, node.seq, node))
        if node.cost <= self.bound:
            heapq.heappush(self.focal, (node.pairs, node.cost, node.seq, node))
        else:
            heapq.heappush(self.pending, (node.cost, node.seq, node))

    def pop(self):
        """Remove the focal node with the fewest conflicting pairs: ``(node, lower bound)``."""
        by_lb, closed = self.by_lb, self.closed
        while by_lb[0][1] in closed:
            closed.discard(heapq.heappop(by_lb)[1])
        lb_min = by_lb[0][0]
        self.bound = self.w * lb_min + _BOUND_EPS
        while self.pending and self.pending[0][0] <= self.bound:
            cost, seq, node = heapq.heappop(self.pending)
            heapq.heappush(self.focal, (node.pairs, cost, seq, node))
        node = heapq.heappop(self.focal)[3]
        closed.add(node.seq)
        return node, lb_min


def _prepare(gmap, starts, goals, cache):
    """Check the instance and the distance cache; return normalised starts, goals, cache."""
    starts, goals = check_instance(gmap, starts, goals)
    cache = cache if cache is not None else DistanceCache(gmap)
    if cache.gmap is not gmap and not (
            cache.gmap.grid.shape == gmap.grid.shape
            and (cache.gmap.grid == gmap.grid).all()):
        raise ValueError("distance_cache belongs to another map")
    return starts, goals, cache


def solve_ecbs(gmap: GridMap, starts: Sequence[Cell], goals: Sequence[Cell], limits: SearchLimits,
               distance_cache: Optional[DistanceCache] = None) -> SolveResult:
    """Solve the instance with ECBS within ``limits`` (bound ``limits.w``).

    ``starts`` are any distinct free cells (a mid-episode state works as is),
    ``goals`` distinct free cells.  Raises ``ValueError`` for input that is not
    a MAPF instance; an unreachable goal gives ``reason="infeasible"``.  The
    returned paths have been checked by :func:`~gatgs_ros.core.validate.first_violation`.
    """
    began = time.perf_counter()
    w, node_limit = float(limits.w), int(limits.node_limit)
    starts, goals, cache = _prepare(gmap, starts, goals, distance_cache)

    def result(success, reason, paths=None, soc=None, lb=None, expanded=0):
        return SolveResult(success, paths, reason, soc, lb, expanded,
                           time.perf_counter() - began)

    if unreachable_agent(cache, starts, goals) is not None:
        return result(False, "infeasible")
    clock = _Clock(began + limits.time_limit_s, limits.clock_check_every)
    search = _Ecbs(gmap, starts, goals, w, cache, clock)
    open_list = _OpenList(w)
    lb_min, expanded = None, 0
    try:
        open_list.push(search.root())
        while open_list:
            clock.check()
            node, lb_min = open_list.pop()
            if not node.conflicts:
                paths = [[search.grid.cell(v) for v in p.cells] for p in node.paths]
                violation = first_violation(gmap, paths, starts, goals)
                if violation is not None:
                    raise RuntimeError(f"ECBS built an invalid solution: {violation}")
                return result(True, "solved", paths, node.cost, lb_min, expanded)
            if expanded >= node_limit:
                return result(False, "node_limit", lb=lb_min, expanded=expanded)
            expanded += 1
            for child in search.expand(node, open_list.bound):
                open_list.push(child)
    except SearchTimeout:
        return result(False, "time_limit", lb=lb_min, expanded=expanded)
    return result(False, "infeasible", lb=lb_min, expanded=expanded)
