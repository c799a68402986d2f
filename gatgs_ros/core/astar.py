"""Single-agent planning on the static map: A* and true-distance fields.

Other agents are ignored here (paper section 4.2, channel 3), except by
:func:`detour_path`, which walks around the cells of the robots one sees (the
strategy switch's ``fov_detour`` route).  The same functions serve the
observation's path channel, the strategy switch, and the heuristics of ECBS.
Written by hand because the field's graph libraries (networkx) are far slower
on grids and cannot give the deterministic tie-break the simulator and the ROS
agents must share.
"""

from __future__ import annotations

import heapq
from collections import deque
from typing import Callable, Collection, List, Optional, Tuple

import numpy as np

from .grid import Cell, GridMap, MOVE_ACTIONS, apply_action

UNREACHABLE = -1


def manhattan(a: Cell, b: Cell) -> int:
    """Manhattan distance, the admissible heuristic on a 4-connected grid."""
    return abs(a[0] - b[0]) + abs(a[1] - b[1])


def bfs_distances(gmap: GridMap, goal: Cell) -> np.ndarray:
    """Return the true distance of every cell to ``goal`` (reverse BFS).

    Unreachable cells and obstacles hold ``UNREACHABLE``.  Since moves are
    symmetric, distance to the goal equals distance from it.  The search runs
    on flat Python lists over the map framed by a border of obstacles (no
    bounds checks): ECBS needs one field per agent, on maps up to 65x65 and
    beyond, and this is an order of magnitude faster than cell tuples.
    """
    dist = np.full(gmap.grid.shape, UNREACHABLE, dtype=np.int32)
    if not gmap.is_free(goal):
        return dist
    height, width = gmap.grid.shape
    stride = width + 2
    framed = np.zeros((height + 2, stride), dtype=bool)
    framed[1:-1, 1:-1] = gmap.grid == 0
    free = framed.ravel().tolist()
    flat = [UNREACHABLE] * len(free)
    source = (goal[0] + 1) * stride + goal[1] + 1
    flat[source] = 0
    queue = [source]
    for cell in queue:  # the list grows while it is read: a FIFO queue
        d = flat[cell] + 1
        for nxt in (cell - stride, cell + stride, cell - 1, cell + 1):
            if free[nxt] and flat[nxt] == UNREACHABLE:
                flat[nxt] = d
                queue.append(nxt)
    dist[:, :] = np.asarray(flat, dtype=np.int32).reshape(height + 2, stride)[1:-1, 1:-1]
    return dist


class DistanceCache:
    """Reverse-BFS distance fields per goal on one map, computed once each."""

    def __init__(self, gmap: GridMap):
        self.gmap = gmap
        self._fields = {}

    def field(self, goal: Cell) -> np.ndarray:
        """Return the distance field of ``goal`` (cached)."""
        goal = (int(goal[0]), int(goal[1]))
        found = self._fields.get(goal)
        if found is None:
            found = bfs_distances(self.gmap, goal)
            self._fields[goal] = found
        return found

    def distance(self, start: Cell, goal: Cell) -> int:
        """Return the true shortest-path length, or ``UNREACHABLE``."""
        return int(self.field(goal)[start[0], start[1]])


def astar(
    gmap: GridMap,
    start: Cell,
    goal: Cell,
    heuristic: Optional[Callable[[Cell], int]] = None,
) -> Optional[List[Cell]]:
    """Shortest path from ``start`` to ``goal`` inclusive, or ``None`` if unreachable.

    Ties on ``f`` go to the larger ``g`` (deeper node), then to the order of
    insertion, with neighbours expanded in the fixed action order up, down, left,
    right: the result is deterministic for given inputs.
    """
    start = (int(start[0]), int(start[1]))
    goal = (int(goal[0]), int(goal[1]))
    if not (gmap.is_free(start) and gmap.is_free(goal)):
        return None
    h = heuristic or (lambda cell: manhattan(cell, goal))
    counter = 0
    open_heap = [(h(start), 0, counter, start)]
    g_best = {start: 0}
    parent = {start: None}
    while open_heap:
        _, neg_g, _, cell = heapq.heappop(open_heap)
        g = -neg_g
        if g > g_best[cell]:
            continue
        if cell == goal:
            path = []
            while cell is not None:
                path.append(cell)
                cell = parent[cell]
            return path[::-1]
        for action in MOVE_ACTIONS:
            nxt = apply_action(cell, action)
            if not gmap.is_free(nxt):
                continue
            ng = g + 1
            if ng < g_best.get(nxt, ng + 1):
                g_best[nxt] = ng
                parent[nxt] = cell
                counter += 1
                heapq.heappush(open_heap, (ng + h(nxt), -ng, counter, nxt))
    return None


def path_along_field(field: np.ndarray, start: Cell) -> Optional[List[Cell]]:
    """Follow a distance field downhill from ``start``: a shortest path to its goal.

    Equivalent to A* with the perfect heuristic; the first action (up, down,
    left, right) that lowers the distance wins, so the path is deterministic.
    """
    cell = (int(start[0]), int(start[1]))
    h, w = field.shape
    if not (0 <= cell[0] < h and 0 <= cell[1] < w) or field[cell] == UNREACHABLE:
        return None
    path = [cell]
    while field[cell] > 0:
        d = field[cell]
        for action in MOVE_ACTIONS:
            nxt = apply_action(cell, action)
            if 0 <= nxt[0] < h and 0 <= nxt[1] < w and field[nxt] == d - 1:
                cell = nxt
                break
        path.append(cell)
    return path


def detour_path(gmap: GridMap, field: np.ndarray, start: Cell, blocked: Collection[Cell],
                half: Tuple[int, int]) -> Optional[List[Cell]]:
    """Return a shortest way from ``start`` toward ``field``'s goal around ``blocked`` cells.

    Breadth-first over the free cells within ``half = (rows, cols)`` of
    ``start`` (a robot's FOV) that are not ``blocked`` (the cells of the robots
    it sees).  A reached cell ``c`` costs its steps from ``start`` plus
    ``field[c]``: the rest of the way on the static map, where the robot sees
    nobody.  Returns the path to the cheapest cell (ties: fewer steps, then
    the first reached; moves in ``MOVE_ACTIONS`` order, so deterministic like
    :func:`path_along_field`), or None when no other cell can be reached.
    """
    start = (int(start[0]), int(start[1]))
    blocked = set(blocked)
    parent = {start: None}
    steps = {start: 0}
    frontier = deque([start])
    best, best_cost = None, None
    while frontier:
        cell = frontier.popleft()
        if cell != start and field[cell] != UNREACHABLE:
            cost = steps[cell] + int(field[cell])
            if best_cost is None or cost < best_cost:  # BFS order: ties go to fewer steps
                best, best_cost = cell, cost
        for action in MOVE_ACTIONS:
            nxt = apply_action(cell, action)
            if nxt in parent or nxt in blocked or not gmap.is_free(nxt) \
                    or abs(nxt[0] - start[0]) > half[0] or abs(nxt[1] - start[1]) > half[1]:
                continue
            parent[nxt] = cell
            steps[nxt] = steps[cell] + 1
            frontier.append(nxt)
    if best is None:
        return None
    path = [best]
    while parent[path[-1]] is not None:
        path.append(parent[path[-1]])
    return path[::-1]
