"""The obstacle channel of a robot's observation: what its own sensor message says."""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np


class SensorWindow:
    """The obstacle channel of a robot's observation: its sensor's current FOV window.

    Given to :class:`~gatgs_ros.policy.api.AgentBrain` as its ``windows``, so the
    observation's obstacles are what the robot's sensor message says, not a
    window of the static map.
    """

    def __init__(self):
        self.cell: Optional[Tuple[int, int]] = None
        self.window: Optional[np.ndarray] = None

    def update(self, cell: Tuple[int, int], window: np.ndarray) -> None:
        """Take the reading of a sense message: the robot's cell and its FOV window."""
        self.cell, self.window = (int(cell[0]), int(cell[1])), window

    def __call__(self, rows, cols) -> np.ndarray:
        """Return ``[1, r_h, r_w]``: the window, for the robot's own cell only."""
        if len(rows) != 1 or (int(rows[0]), int(cols[0])) != self.cell:
            raise ValueError(f"the sensor window is of cell {self.cell}, not of "
                             f"{list(zip(rows, cols))}")
        return self.window[None]
