"""The conflict rules of the grid world, and a validator that names the first broken one.

One checker shared by the simulator, the experts and the tests, so "collision"
means the same everywhere.  ``paths[i][t]`` is agent ``i``'s cell at time ``t``;
a shorter path is padded with its last cell (agents wait at the end forever).
Rules, checked time step by time step:

* ``off_map`` / ``obstacle``: a cell outside the map or on an obstacle;
* ``jump``: consecutive cells that are neither equal nor 4-neighbours;
* ``vertex``: two agents in one cell at one time;
* ``edge``: two agents swapping cells between ``t - 1`` and ``t``;
* ``start`` / ``goal``: a path not beginning at its start or not ending at its
  goal (only when starts or goals are given).

Following (moving into a cell its occupant leaves at the same step) is allowed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Sequence

from .grid import Cell, GridMap


class InvalidSolutionError(ValueError):
    """A set of paths that breaks a rule; ``violation`` says which and where."""

    def __init__(self, violation: "Violation"):
        super().__init__(str(violation))
        self.violation = violation


@dataclass(frozen=True)
class Violation:
    """The first broken rule: which kind, which agent, when, where, and with whom."""

    kind: str
    agent: int
    time: int
    cell: Cell
    other: Optional[int] = None

    def __str__(self):
        where = f"agent {self.agent} at t={self.time} in {self.cell}"
        if self.kind == "vertex":
            return f"vertex conflict: agents {self.agent} and {self.other} both in " \
                   f"{self.cell} at t={self.time}"
        if self.kind == "edge":
            return f"edge conflict: agents {self.agent} and {self.other} swap cells, " \
                   f"agent {self.agent} entering {self.cell} at t={self.time}"
        messages = {
            "obstacle": f"{where} is on an obstacle",
            "off_map": f"{where} is off the map",
            "jump": f"{where} jumped from a cell that is not adjacent",
            "start": f"{where}: path does not begin at the agent's start",
            "goal": f"{where}: path does not end at the agent's goal",
        }
        return messages.get(self.kind, f"{self.kind}: {where}")


def _check_lengths(paths, cells, what):
    if cells is not None and len(cells) != len(paths):
        raise ValueError(f"{len(paths)} paths but {len(cells)} {what}")


def first_violation(
    gmap: GridMap,
    paths: Sequence[Sequence[Cell]],
    starts: Optional[Sequence[Cell]] = None,
    goals: Optional[Sequence[Cell]] = None,
) -> Optional[Violation]:
    """Return the earliest broken rule in ``paths``, or ``None`` for a valid solution.

    Start mismatches come first (time 0), then the time steps in order, within a
    step the agents in order; goal mismatches are reported at the last step.
    """
    _check_lengths(paths, starts, "starts")
    _check_lengths(paths, goals, "goals")
    paths = [[(int(c[0]), int(c[1])) for c in path] for path in paths]
    for agent, path in enumerate(paths):
        if not path:
            raise ValueError(f"the path of agent {agent} is empty")
    if starts is not None:
        for agent, (path, start) in enumerate(zip(paths, starts)):
            if path[0] != tuple(start):
                return Violation("start", agent, 0, path[0])
    horizon = max((len(p) for p in paths), default=0)
    height, width = gmap.height, gmap.width
    blocked = gmap.grid.tolist()   # plain lists: this runs on every expert solution
    previous: List[Cell] = []
    for t in range(horizon):
        current = [path[t] if t < len(path) else path[-1] for path in paths]
        occupant = {}
        for agent, cell in enumerate(current):
            if not (0 <= cell[0] < height and 0 <= cell[1] < width):
                return Violation("off_map", agent, t, cell)
            if blocked[cell[0]][cell[1]]:
                return Violation("obstacle", agent, t, cell)
            if t and abs(cell[0] - previous[agent][0]) + abs(cell[1] - previous[agent][1]) > 1:
                return Violation("jump", agent, t, cell)
            if cell in occupant:
                return Violation("vertex", occupant[cell], t, cell, agent)
            occupant[cell] = agent
        if t:
            moves = {}
            for agent, (before, after) in enumerate(zip(previous, current)):
                if before == after:
                    continue
                other = moves.get((after, before))
                if other is not None:
                    return Violation("edge", other, t, before, agent)
                moves[(before, after)] = agent
        previous = current
    if goals is not None:
        for agent, (path, goal) in enumerate(zip(paths, goals)):
            if path[-1] != tuple(goal):
                return Violation("goal", agent, horizon - 1, path[-1])
    return None


def validate_paths(
    gmap: GridMap,
    paths: Sequence[Sequence[Cell]],
    starts: Optional[Sequence[Cell]] = None,
    goals: Optional[Sequence[Cell]] = None,
) -> None:
    """Raise :class:`InvalidSolutionError` with the first violation, if any."""
    violation = first_violation(gmap, paths, starts, goals)
    if violation is not None:
        raise InvalidSolutionError(violation)
