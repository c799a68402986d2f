"""The grid world of the paper (section 3): one definition of cells, actions and moves.

Cells are ``(row, col)`` tuples of ints, row 0 at the top, as numpy indexes the
occupancy array.  File formats (MovingAI, solution JSON) use ``x = col, y = row``;
only :mod:`gatgs_ros.core.movingai` converts.  The map is a ``uint8`` array with
0 free and 1 obstacle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Iterator, Tuple

import numpy as np

Cell = Tuple[int, int]

# The five actions of the paper.  The index is the action id used by the policy
# output, the datasets and the ROS messages.
UP, DOWN, LEFT, RIGHT, STAY = 0, 1, 2, 3, 4
ACTION_NAMES = ("up", "down", "left", "right", "stay")
NUM_ACTIONS = len(ACTION_NAMES)
DELTAS = ((-1, 0), (1, 0), (0, -1), (0, 1), (0, 0))
MOVE_ACTIONS = (UP, DOWN, LEFT, RIGHT)


def apply_action(cell: Cell, action: int) -> Cell:
    """Return the cell reached from ``cell`` by ``action`` (no bounds check)."""
    dr, dc = DELTAS[action]
    return (cell[0] + dr, cell[1] + dc)


def action_between(a: Cell, b: Cell) -> int:
    """Return the action that moves from ``a`` to the 4-neighbour-or-equal ``b``."""
    delta = (b[0] - a[0], b[1] - a[1])
    try:
        return DELTAS.index(delta)
    except ValueError:
        raise ValueError(f"cells {a} and {b} are not adjacent") from None


@dataclass(frozen=True)
class GridMap:
    """A static 4-connected grid: ``grid[r, c] == 1`` is an obstacle."""

    grid: np.ndarray
    name: str = ""

    def __post_init__(self):
        g = np.asarray(self.grid, dtype=np.uint8)
        if g.ndim != 2 or g.size == 0:
            raise ValueError("a grid map must be a non-empty 2-D array")
        if not np.isin(g, (0, 1)).all():
            raise ValueError("grid cells must be 0 (free) or 1 (obstacle)")
        g.setflags(write=False)
        object.__setattr__(self, "grid", g)

    @property
    def height(self) -> int:
        """Number of rows (``l_h``)."""
        return int(self.grid.shape[0])

    @property
    def width(self) -> int:
        """Number of columns (``l_w``)."""
        return int(self.grid.shape[1])

    def in_bounds(self, cell: Cell) -> bool:
        """Whether ``cell`` lies on the map."""
        return 0 <= cell[0] < self.height and 0 <= cell[1] < self.width

    def is_free(self, cell: Cell) -> bool:
        """Whether ``cell`` is on the map and not an obstacle."""
        return self.in_bounds(cell) and self.grid[cell[0], cell[1]] == 0

    def neighbours(self, cell: Cell) -> Iterator[Cell]:
        """Free 4-neighbours of ``cell`` (the cell itself excluded)."""
        for action in MOVE_ACTIONS:
            nxt = apply_action(cell, action)
            if self.is_free(nxt):
                yield nxt

    def adjacency(self) -> Dict[Cell, Tuple[Cell, ...]]:
        """Every free cell's free 4-neighbours, built once per map (PIBT asks every step)."""
        adjacency = self.__dict__.get("_adjacency")
        if adjacency is None:
            adjacency = {cell: tuple(self.neighbours(cell)) for cell in self.free_cells()}
            object.__setattr__(self, "_adjacency", adjacency)
        return adjacency

    def free_cells(self) -> list:
        """All free cells in row-major order."""
        return [(int(r), int(c)) for r, c in zip(*np.nonzero(self.grid == 0))]
