"""One step of PIBT, Priority Inheritance with Backtracking (Okumura et al., 2019).

The shield of CS-PIBT (Veerapaneni et al., ICAPS 2024): every robot hands in a
full order of the five actions (:mod:`gatgs_ros.core.preferences`) and PIBT gives
each the first cell of its order that is still free, in priority order.  A robot
that wants a cell another, not yet planned robot stands on lends that robot its
priority: the occupant must plan now and may not take the asker's cell (no
swaps); if it cannot move anywhere, the asker backtracks to its next choice.
So a stuck robot tries its second, third ... choice instead of freezing, which
is what breaks the deadlocks of the idle shield (:mod:`gatgs_ros.core.shielding`).

Vertex and swap conflicts cannot arise; following into a cell being vacated and
rotations are allowed (the rules of :mod:`gatgs_ros.core.validate`).

**Priorities** (:class:`Priorities`, as in CS-PIBT): a robot's priority is the
number of steps since it last stood at its goal, ties broken by its start's
distance to the goal (the fraction ``d_i / max d`` of the paper orders as
``d_i``), then by the lower robot id.  Integers only, so every arbiter that
steps the same episode orders the robots identically.

Written by hand: PIBT is a few dozen lines and no maintained Python package
offers a one-step PIBT over given preference orders.
"""

from __future__ import annotations

import sys
from typing import Dict, List, Optional, Sequence

from .grid import DELTAS, STAY, Cell, GridMap


class Priorities:
    """The PIBT priorities of one episode, updated once per step."""

    def __init__(self, start_distances: Sequence[int]):
        self.base = [max(0, int(d)) for d in start_distances]
        self.waiting = [0] * len(self.base)

    def update(self, at_goal: Sequence[bool]) -> None:
        """Start a step: +1 for a robot away from its goal, reset for one at it."""
        self.waiting = [0 if g else w + 1 for w, g in zip(self.waiting, at_goal)]

    def order(self) -> List[int]:
        """Robot ids, highest priority first."""
        return sorted(range(len(self.base)), key=lambda i: (-self.waiting[i], -self.base[i], i))


def pibt_step(gmap: GridMap, positions: Sequence[Cell], preferences: Sequence[Sequence[int]],
              order: Sequence[int]) -> List[int]:
    """Return one safe action per robot: PIBT over ``preferences`` in priority ``order``.

    ``positions`` must be distinct free cells; ``preferences[i]`` lists robot
    ``i``'s actions best first (a shorter list, e.g. ``[STAY]``, limits it to
    those); moves off the map or into obstacles are skipped.
    """
    n = len(positions)
    pos = [(int(p[0]), int(p[1])) for p in positions]
    if len(preferences) != n:
        raise ValueError(f"{n} positions but {len(preferences)} preference orders")
    occupant: Dict[Cell, int] = {c: i for i, c in enumerate(pos)}
    if len(occupant) != n:
        raise ValueError("two agents share a cell before shielding")
    reserved: Dict[Cell, int] = {}
    chosen: List[Optional[int]] = [None] * n

    def plan(i: int, asker: Optional[Cell]) -> bool:
        here = pos[i]
        for a in preferences[i]:
            dr, dc = DELTAS[a]
            cell = (here[0] + dr, here[1] + dc)
            if cell in reserved or cell == asker or (a != STAY and not gmap.is_free(cell)):
                continue
            reserved[cell] = i
            chosen[i] = a
            k = occupant.get(cell)
            if k is not None and k != i and chosen[k] is None and not plan(k, here):
                continue  # the occupant cannot leave: backtrack to the next choice
            return True
        chosen[i] = STAY
        reserved[here] = i
        return False

    if sys.getrecursionlimit() < n + 100:  # a chain of inheritance is at most n deep
        sys.setrecursionlimit(n + 100)
    for i in order:
        if chosen[i] is None:
            plan(int(i), None)
    return [STAY if a is None else a for a in chosen]
