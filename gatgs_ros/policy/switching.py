"""Strategy switching (paper section 4.7): escape local traps along the static A* path.

Each agent keeps its own visit counter matrix ``C`` (map-sized, zeros at the
start) and a mode, ``"learned"`` or ``"expert"``.  :meth:`StrategySwitch.begin_step`
is called once per step with the agent's current cell, before it decides:

* **At its goal** the agent is in learned mode, stays, and is never switched;
  nothing is counted.
* **Expert mode ends** (control goes back to the learned policy) when the agent
  has taken ``eta`` expert decisions, or stands on the boundary of the FOV it
  had at the trigger cell (``|dr| == r_h // 2`` or ``|dc| == r_w // 2`` from that
  cell), whichever comes first.  An expert decision that collision shielding
  turned into "stay" still counts, so expert mode always ends.
* **In learned mode** the current cell's count is incremented; when it exceeds
  ``delta`` (the ``delta + 1``-th visit, counting every step the agent spends in
  the cell, staying included) the agent switches to expert mode for this step.

**Counts after handing back.**  The whole counter matrix is cleared at every
switch to expert mode and nothing is counted while in expert mode, so after
handing back a cell must again be visited ``delta + 1`` times before the next
switch: the mechanism cannot re-trigger on stale counts forever.

The expert action is the first move of the static A* path from the current
cell (:func:`gatgs_ros.core.astar.path_along_field`, deterministic everywhere):
route ``static_path``, the paper's.  Route ``fov_detour`` (an option, not in
the paper) follows the shortest way around the robots in the FOV instead
(:meth:`gatgs_ros.policy.api.AgentBrain.expert_path`); the counting and the
hand-back rules are the same.
"""

from __future__ import annotations

from typing import Optional, Sequence, Tuple

import numpy as np

from gatgs_ros.core.grid import STAY, Cell, action_between

LEARNED, EXPERT = "learned", "expert"
STATIC_PATH, FOV_DETOUR = "static_path", "fov_detour"
ROUTES = (STATIC_PATH, FOV_DETOUR)


class StrategySwitch:
    """One agent's trap detector and mode (see the module doc)."""

    def __init__(self, shape: Tuple[int, int], delta: int, eta: int,
                 half_fov: Tuple[int, int], enabled: bool = True):
        if delta < 0 or eta < 1:
            raise ValueError("switching needs delta >= 0 and eta >= 1")
        self.delta = int(delta)
        self.eta = int(eta)
        self.half_fov = (int(half_fov[0]), int(half_fov[1]))
        self.enabled = bool(enabled)
        self.visits = np.zeros(shape, dtype=np.int32)
        self.mode = LEARNED
        self.anchor: Optional[Cell] = None
        self.expert_steps = 0
        self.switches = 0

    def _on_anchor_boundary(self, cell: Cell) -> bool:
        dr = abs(cell[0] - self.anchor[0])
        dc = abs(cell[1] - self.anchor[1])
        return dr >= self.half_fov[0] or dc >= self.half_fov[1]

    def begin_step(self, cell: Cell, at_goal: bool) -> str:
        """Update the counter and the mode for a step starting in ``cell``; return the mode."""
        cell = (int(cell[0]), int(cell[1]))
        if at_goal or not self.enabled:
            self.mode = LEARNED
            self.anchor = None
            return self.mode
        if self.mode == EXPERT and (self.expert_steps >= self.eta
                                    or self._on_anchor_boundary(cell)):
            self.mode = LEARNED
            self.anchor = None
        if self.mode == LEARNED:
            self.visits[cell] += 1
            if self.visits[cell] > self.delta:
                self.mode = EXPERT
                self.anchor = cell
                self.expert_steps = 0
                self.switches += 1
                self.visits[:] = 0
        return self.mode

    def expert_action(self, path: Optional[Sequence[Cell]]) -> int:
        """Return the next move along ``path`` (from the current cell); counts the step."""
        self.expert_steps += 1
        if not path or len(path) < 2:
            return STAY
        return action_between(tuple(path[0]), tuple(path[1]))
