"""The ``pibt`` baseline: every robot prefers the moves that bring it closer to its goal.

Nothing is learned and nothing is exchanged: a robot's full order of the five
actions is its goal-distance field's, ties broken by its own reproducible draws
(:func:`gatgs_ros.core.preferences.uniforms` of ``(seed, robot, step)``), and PIBT
makes the orders safe.  :class:`RuleBrain` is one robot's decision, used alike by
the in-process :class:`BaselinePlanner` (every robot of an episode) and by a ROS
``agent`` run with ``variant:=pibt`` (one robot, from its own sense), so both give
the same orders bit for bit.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Optional, Sequence, Tuple

from gatgs_ros.core.arbiter import PIBT, Arbiter, ShieldSettings
from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.grid import STAY, Cell, GridMap
from gatgs_ros.core.preferences import distance_preferences, uniforms

from .api import StepResult

BASELINE_MODE = "rule"  # the mode the baseline's robots report


class RuleBrain:
    """One robot of the baseline: its goal's distance field and its order each step."""

    def __init__(self, gmap: GridMap, goal: Cell, robot: int,
                 distances: Optional[DistanceCache] = None):
        self.gmap = gmap
        self.robot = int(robot)
        self.distances = distances if distances is not None else DistanceCache(gmap)
        self.set_goal(goal)

    def set_goal(self, goal: Cell) -> None:
        """Head for ``goal`` from now on (a lifelong episode's next task)."""
        self.goal = (int(goal[0]), int(goal[1]))
        self.field = self.distances.field(self.goal)

    def preferences(self, position: Cell, step: int, seed: int) -> Tuple[int, ...]:
        """Return the robot's order of the five actions at ``position`` in ``step``."""
        return distance_preferences(self.field, self.gmap, position,
                                    draws=uniforms(seed, self.robot, step))


class BaselinePlanner:
    """The ``pibt`` baseline of a whole episode: one :class:`RuleBrain` a robot, PIBT."""

    def __init__(self, gmap, goals: Sequence[Cell], distances: DistanceCache,
                 settings: ShieldSettings):
        self.gmap = gmap
        self.brains = [RuleBrain(gmap, g, i, distances) for i, g in enumerate(goals)]
        settings = replace(settings, shield=PIBT)  # PIBT whatever the episode's shield
        self.arbiter = Arbiter(settings, gmap, [b.goal for b in self.brains], distances)
        self.seed = settings.rule.seed
        self.steps = 0

    def set_goal(self, robot: int, goal, position) -> None:
        """Give ``robot`` its next goal, between two steps (lifelong)."""
        self.brains[robot].set_goal(goal)
        self.arbiter.set_goal(robot, goal, position)

    def step(self, positions) -> StepResult:
        """One step of every robot (equal moves in the order of each robot's draws)."""
        prefs = [b.preferences(p, self.steps, self.seed)
                 for b, p in zip(self.brains, positions)]
        self.steps += 1
        n = len(positions)
        return StepResult(actions=self.arbiter.resolve(positions, [STAY] * n, prefs),
                          proposed=[p[0] for p in prefs], transfers=[0] * n,
                          requests=[()] * n, modes=[BASELINE_MODE] * n, preferences=prefs)
