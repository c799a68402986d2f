"""One step of PIBT, Priority Inheritance with Backtracking (Okumura et al., 2019), with swap.

The shield of CS-PIBT (Veerapaneni et al., ICAPS 2024): every robot hands in a
full order of the five actions (:mod:`gatgs_ros.core.preferences`) and PIBT gives
each the first cell of its order that is still free, in priority order.  A robot
that wants a cell another, not yet planned robot stands on lends that robot its
priority: the occupant must plan now and may not take the asker's cell (no
swaps); if it cannot move anywhere, the asker backtracks to its next choice.
So a stuck robot tries its second, third ... choice instead of freezing, which
is what breaks the deadlocks of the idle shield (:mod:`gatgs_ros.core.shielding`).

**Swap** (Okumura, LaCAM*, IJCAI 2023; the ``swap`` setting): plain PIBT
livelocks when two robots must pass each other in a corridor with no room to
pass: each push sends the other back the way it came.  With the robots' goal
distance fields given, a robot ``i`` whose first choice is the cell of an
unplanned robot ``j`` first checks

* *required*: walking from ``j``'s cell away from ``i`` along a corridor (one
  way on at every cell; dead ends holding a robot parked on its goal count as
  walls), ``i`` keeps getting closer to its goal until the corridor ends, and
  at the end ``j`` would be closer to its own goal in ``i``'s place;
* *possible*: walking from ``i``'s cell away from ``j``, a cell with two ways
  on comes before a dead end, so there is room to let ``j`` by.

When both hold, ``i`` tries its cells in reverse order (it backs off) and, once
it has moved and its cell is still free, *pulls* ``j`` into it.  The *clear*
case applies the same test one step ahead, to a neighbour that would follow
``i`` into a corridor where the two would then be stuck.  A pull only moves a
robot along an action of its own order, so a robot that sent a single action
is never pulled.

**Hindrance** (Okumura & Nagai, "Lightweight and Effective Preference
Construction in PIBT for Large-Scale Multi-Agent Pathfinding", SoCS 2025; the
``hindrance`` setting): of two cells equally far from ``i``'s goal, the one that
stands in fewer unplanned neighbours' way is better, a neighbour ``j`` being in
the way when the cell is closer to ``j``'s goal than ``j``'s own cell.  When
``i`` plans, the actions of its order that reach equally distant cells and stand
next to each other in it are re-ranked by that count (a stable sort: the order
stays the robot's wherever the count ties), so a learned order is changed only
between moves it could not tell apart by distance, and a distance order becomes
(distance, hindrance, tie-break).  In crowds it keeps robots off the cells their
neighbours are heading for (docs/results.md: lifelong throughput with 64 robots on
random 20x20 maps +2.9% for PIBT, +1.2% for GAT-GS; lower sums of costs on every
dense preset).

Vertex and swap conflicts cannot arise; following into a cell being vacated and
rotations are allowed (the rules of :mod:`gatgs_ros.core.validate`).

**Priorities** (:class:`Priorities`, as in CS-PIBT): a robot's priority is the
number of steps since it last stood at its goal, ties broken by its start's
distance to the goal (the fraction ``d_i / max d`` of the paper orders as
``d_i``), then by the lower robot id.  Integers only, so every arbiter that
steps the same episode orders the robots identically.

Written by hand: PIBT is a few dozen lines and no maintained Python package
offers a one-step PIBT (with swap) over given preference orders.
"""

from __future__ import annotations

import sys
from typing import (Callable, Container, Dict, FrozenSet, List, Mapping, Optional, Sequence,
                    Tuple)

import numpy as np

from .grid import DELTAS, STAY, Cell, GridMap, action_between


class Priorities:
    """The PIBT priorities of one episode, updated once per step."""

    def __init__(self, start_distances: Sequence[int]):
        self.base = [max(0, int(d)) for d in start_distances]
        self.waiting = [0] * len(self.base)

    def update(self, at_goal: Sequence[bool]) -> None:
        """Start a step: +1 for a robot away from its goal, reset for one at it."""
        self.waiting = [0 if g else w + 1 for w, g in zip(self.waiting, at_goal)]

    def restart(self, robot: int, distance: int) -> None:
        """Restart a robot with a new goal: no waiting, ``distance`` (to it) as tie-break."""
        self.waiting[robot] = 0
        self.base[robot] = max(0, int(distance))

    def order(self) -> List[int]:
        """Robot ids, highest priority first."""
        return sorted(range(len(self.base)), key=lambda i: (-self.waiting[i], -self.base[i], i))


def field_distance(field: np.ndarray, cell: Cell) -> float:
    """Return a goal-distance field's value at ``cell``: ``inf`` where the goal is unreachable."""
    d = int(field[cell[0], cell[1]])
    return d if d >= 0 else float("inf")


def parked_dead_ends(ways: Mapping[Cell, Sequence[Cell]], positions: Sequence[Cell],
                     goals: Sequence[Cell]) -> FrozenSet[Cell]:
    """Return the dead-end cells a robot stands on as its goal: walls for the swap walks."""
    return frozenset(p for p, g in zip(positions, goals) if p == g and len(ways.get(p, ())) == 1)


def onward(ways: Mapping[Cell, Sequence[Cell]], walls: Container[Cell], behind: Cell,
           ahead: Cell) -> List[Cell]:
    """Return the cells to go on to from ``ahead``: not back, not into a parked dead end."""
    return [u for u in ways.get(ahead, ()) if u != behind and u not in walls]


def swap_required(ways: Mapping[Cell, Sequence[Cell]], walls: Container[Cell],
                  pusher: np.ndarray, puller: np.ndarray, v_pusher: Cell,
                  v_puller: Cell) -> bool:
    """Whether pushing along the corridor ahead fails and the two must swap (module doc).

    ``pusher`` and ``puller`` are the two robots' goal-distance fields.
    """
    while field_distance(pusher, v_puller) < field_distance(pusher, v_pusher):
        on = onward(ways, walls, v_pusher, v_puller)
        if len(on) >= 2:
            return False  # room to pass: pushing works
        if not on:
            break
        v_pusher, v_puller = v_puller, on[0]
    return field_distance(puller, v_pusher) < field_distance(puller, v_puller) and (
        field_distance(pusher, v_pusher) == 0
        or field_distance(pusher, v_puller) < field_distance(pusher, v_pusher))


def swap_possible(ways: Mapping[Cell, Sequence[Cell]], walls: Container[Cell], v_pusher: Cell,
                  v_puller: Cell) -> bool:
    """Whether, walking from ``v_puller`` away from ``v_pusher``, there is room to let by."""
    origin = v_pusher
    for _ in range(len(ways) + 1):
        if v_puller == origin:
            return False
        on = onward(ways, walls, v_pusher, v_puller)
        if len(on) >= 2:
            return True
        if not on:
            return False
        v_pusher, v_puller = v_puller, on[0]
    return False


def first_cell(ways: Mapping[Cell, Sequence[Cell]], here: Cell, choices: Sequence[int]) -> Cell:
    """Return the cell of the first action in ``choices`` that stays on free cells."""
    for a in choices:
        cell = (here[0] + DELTAS[a][0], here[1] + DELTAS[a][1])
        if a == STAY or cell in ways:
            return cell
    return here


def rank_by_hindrance(ways: Mapping[Cell, Sequence[Cell]], here: Cell, choices: Sequence[int],
                      field: np.ndarray, in_the_way: Callable[[Cell], int]) -> List[int]:
    """Re-rank each run of adjacent, equally distant choices by ``in_the_way`` (module doc)."""
    out: List[int] = []
    run: List[Tuple[int, Cell]] = []
    run_dist = None

    def flush():
        if len(run) > 1:
            run.sort(key=lambda t: in_the_way(t[1]))
        out.extend(b for b, _ in run)

    for a in choices:
        cell = (here[0] + DELTAS[a][0], here[1] + DELTAS[a][1])
        d = field_distance(field, cell) if a == STAY or cell in ways else None
        if run and d is not None and d == run_dist:
            run.append((a, cell))
            continue
        flush()
        run, run_dist = [(a, cell)], d
    flush()
    return out


def pibt_step(gmap: GridMap, positions: Sequence[Cell], preferences: Sequence[Sequence[int]],
              order: Sequence[int], goals: Optional[Sequence[Cell]] = None,
              fields: Optional[Sequence[np.ndarray]] = None, swap: bool = True,
              hindrance: bool = False) -> List[int]:
    """Return one safe action per robot: PIBT over ``preferences`` in priority ``order``.

    ``positions`` must be distinct free cells; ``preferences[i]`` lists robot
    ``i``'s actions best first (a shorter list, e.g. ``[STAY]``, limits it to
    those); moves off the map or into obstacles are skipped.  With ``goals``
    and ``fields`` (each robot's goal-distance field,
    :meth:`gatgs_ros.core.astar.DistanceCache.field`) PIBT swaps unless ``swap``
    is false, and re-ranks by hindrance when ``hindrance`` is true (module doc).
    """
    n = len(positions)
    pos = [(int(p[0]), int(p[1])) for p in positions]
    if len(preferences) != n:
        raise ValueError(f"{n} positions but {len(preferences)} preference orders")
    occupant: Dict[Cell, int] = {c: i for i, c in enumerate(pos)}
    if len(occupant) != n:
        raise ValueError("two agents share a cell before shielding")
    if hindrance and fields is None:
        raise ValueError("hindrance needs one distance field per robot")
    if fields is not None and (goals is None or len(goals) != n or len(fields) != n):
        raise ValueError("swap and hindrance need one goal and one distance field per robot")
    swap = swap and fields is not None
    goal_of = [(int(g[0]), int(g[1])) for g in goals] if swap else []
    reserved: Dict[Cell, int] = {}
    chosen: List[Optional[int]] = [None] * n
    target: List[Optional[Cell]] = [None] * n
    ways = gmap.adjacency()  # free cell -> its free neighbours

    walls = parked_dead_ends(ways, pos, goal_of) if swap else frozenset()

    def swap_partner(i: int, choices: Sequence[int]) -> Optional[int]:
        """Return the robot ``i`` should pull into its cell, or ``None`` (module doc)."""
        here, best = pos[i], first_cell(ways, pos[i], choices)
        j = occupant.get(best)
        if j is not None and j != i and chosen[j] is None \
                and swap_required(ways, walls, fields[i], fields[j], here, best) \
                and swap_possible(ways, walls, best, here):
            return j
        if best != here:  # clear: would a follower get stuck behind i?
            for u in ways.get(here, ()):
                k = occupant.get(u)
                if k is not None and u != best \
                        and swap_required(ways, walls, fields[k], fields[i], here, best) \
                        and swap_possible(ways, walls, best, here):
                    return k
        return None

    def in_the_way(i: int, cell: Cell) -> int:
        """Count the unplanned neighbours of ``cell`` (not ``i``) it is closer to the goal of."""
        count = 0
        for u in ways.get(cell, ()):
            k = occupant.get(u)
            if k is not None and k != i and chosen[k] is None \
                    and field_distance(fields[k], cell) < field_distance(fields[k], u):
                count += 1
        return count

    def plan(i: int) -> bool:
        here = pos[i]
        choices = rank_by_hindrance(ways, here, preferences[i], fields[i],
                                    lambda cell: in_the_way(i, cell)) \
            if hindrance else preferences[i]
        partner = swap_partner(i, choices) if swap else None
        if partner is not None:
            choices = list(reversed(choices))
        for a in choices:
            dr, dc = DELTAS[a]
            cell = (here[0] + dr, here[1] + dc)
            if cell in reserved or (a != STAY and cell not in ways):
                continue
            k = occupant.get(cell)
            if k is not None and k != i and target[k] == here:
                continue  # k is coming into my cell: no swapping places
            reserved[cell] = i
            chosen[i], target[i] = a, cell
            if k is not None and k != i and chosen[k] is None and not plan(k):
                continue  # the occupant cannot leave: backtrack to the next choice
            if partner is not None and chosen[partner] is None and here not in reserved:
                pull = action_between(pos[partner], here)
                if pull in preferences[partner]:
                    reserved[here] = partner
                    chosen[partner], target[partner] = pull, here
            return True
        chosen[i], target[i] = STAY, here
        reserved[here] = i
        return False

    if sys.getrecursionlimit() < n + 100:  # a chain of inheritance is at most n deep
        sys.setrecursionlimit(n + 100)
    for i in order:
        if chosen[i] is None:
            plan(int(i))
    return [STAY if a is None else a for a in chosen]
