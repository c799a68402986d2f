"""Goals at run time: grid_sim's ``/robot_<i>/navigate`` action servers (serve mode).

An operator (``ros2 action send_goal``, :class:`gatgs_ros.fleet.FleetClient`, any
rclpy or rclcpp client) sends robot ``i`` a cell; grid_sim owns the world, so it
serves the action: it checks the goal (:func:`gatgs_ros.core.tasks.goal_problem`),
hands it to the robot between two steps (the robot learns it from its next sense,
and PIBT restarts its priority, as for a lifelong task), publishes feedback after
every step and ends the goal when the robot stands on the cell.  A refused goal
is accepted and ends at once ABORTED with the reason in ``result.message`` (a
plain rejection could not say why); a newer goal for the same robot replaces the
older one; a cancelled goal leaves the robot where it is, idle.  Nothing here
changes what a step computes: a goal only ever changes between steps.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Tuple

from gatgs_msgs.action import Navigate
from gatgs_msgs.msg import RobotAction
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.task import Future

from gatgs_ros.core.cases import component_labels
from gatgs_ros.core.tasks import goal_problem

from . import protocol

REACHED, CANCELLED, REPLACED, STOPPED = "reached", "cancelled", "replaced by a newer goal", \
    "grid_sim stopped"


@dataclass
class _Active:
    """One accepted goal on its way: where to, since when, and its end."""

    handle: object
    goal: Tuple[int, int]
    since: int
    done: Future = field(default_factory=Future)


class NavigateServers:
    """The navigate action of every robot of one grid_sim, and the goals on their way.

    ``give(robot, cell)`` is grid_sim's hook that sets a robot's goal (between
    steps); the episode's ``book`` (:class:`~.episode.EpisodeBook`) says where each
    robot is and how it last decided, ``distances`` (a ``DistanceCache``) how far
    it is from its goal.
    """

    def __init__(self, node, book, gmap, distances,
                 give: Callable[[int, Tuple[int, int]], None]):
        self.node, self.book, self.gmap, self.distances = node, book, gmap, distances
        self.labels = component_labels(gmap)  # the map's regions, for every goal check
        self._give = give
        self.active: Dict[int, _Active] = {}
        self.pending: List[Tuple[int, _Active]] = []  # accepted, given at the next boundary
        self.counts = {"accepted": 0, "refused": 0, "reached": 0, "cancelled": 0,
                       "replaced": 0}
        # rclpy awaits the execute callback only when it is a coroutine function
        self.servers = [
            ActionServer(node, Navigate, protocol.navigate_action(i),
                         execute_callback=functools.partial(self._execute, i),
                         goal_callback=lambda _req: GoalResponse.ACCEPT,
                         cancel_callback=lambda _h: CancelResponse.ACCEPT)
            for i in range(book.num_robots)]

    def _position(self, robot: int) -> Tuple[int, int]:
        return self.book.positions[robot]

    def _mode(self, robot: int) -> int:
        modes = self.book.robots[robot].modes
        return int(modes[-1]) if modes else RobotAction.MODE_LEARNED

    def reserved(self) -> Dict[Tuple[int, int], int]:
        """Goal cells robots are on their way to (the newest goal of each robot)."""
        cells = {a.goal: i for i, a in self.active.items()}
        cells.update({a.goal: i for i, a in self.pending})
        return cells

    async def _execute(self, robot: int, handle):
        goal = (int(handle.request.row), int(handle.request.col))
        problem = goal_problem(self.gmap, robot, goal, self._position(robot), self.reserved(),
                               self.labels)
        if problem is not None:
            self.counts["refused"] += 1
            self.node.get_logger().warning(f"navigate robot {robot} to {list(goal)} "
                                           f"refused: {problem}")
            handle.abort()
            return Navigate.Result(reached=False, steps=0, message=f"refused: {problem}")
        self.counts["accepted"] += 1
        entry = _Active(handle, goal, since=-1)
        for i, older in self.pending:
            if i == robot:  # sent twice before the robot got the first
                self.counts["replaced"] += 1
                _end(older, REPLACED)
        self.pending = [(i, a) for i, a in self.pending if i != robot] + [(robot, entry)]
        outcome, steps = await entry.done
        if outcome == REACHED:
            handle.succeed()
        elif outcome == CANCELLED:
            handle.canceled()
        else:
            handle.abort()
        return Navigate.Result(reached=outcome == REACHED, steps=steps, message=outcome)

    def between_steps(self, step: int) -> None:
        """At a step boundary: end reached and cancelled goals, give the new ones, feedback."""
        for robot, entry in list(self.active.items()):
            here = self._position(robot)
            if entry.handle.is_cancel_requested:
                self._give(robot, here)  # idle where it stands
                self._finish(robot, CANCELLED, step)
            elif here == entry.goal:
                self._finish(robot, REACHED, step)
        for robot, entry in self.pending:
            if entry.done.done():
                continue
            if robot in self.active:
                self._finish(robot, REPLACED, step)
            if entry.handle.is_cancel_requested:  # cancelled before the robot had it
                self.counts["cancelled"] += 1
                _end(entry, CANCELLED, 0)
                continue
            entry.since = step
            self.active[robot] = entry
            self._give(robot, entry.goal)
            if self._position(robot) == entry.goal:
                self._finish(robot, REACHED, step)
        self.pending = []
        for robot, entry in self.active.items():
            r, c = self._position(robot)
            entry.handle.publish_feedback(Navigate.Feedback(
                step=step, row=r, col=c,
                distance=int(self.distances.distance((r, c), entry.goal)),
                mode=self._mode(robot)))

    def _finish(self, robot: int, outcome: str, step: int) -> None:
        entry = self.active.pop(robot)
        key = {REACHED: "reached", CANCELLED: "cancelled", REPLACED: "replaced"}.get(outcome)
        if key:
            self.counts[key] += 1
        _end(entry, outcome, step - entry.since)

    def stop(self, step: int) -> None:
        """grid_sim ends: every goal still on its way ends ABORTED."""
        for robot in list(self.active):
            self._finish(robot, STOPPED, step)
        for _, entry in self.pending:
            _end(entry, STOPPED, 0)
        self.pending = []

    def summary(self) -> dict:
        """Return the goal counts for the result (and how many are still on their way)."""
        return dict(self.counts, active=len(self.active))


def _end(entry: _Active, outcome: str, steps: int = 0) -> None:
    if not entry.done.done():
        entry.done.set_result((outcome, max(0, int(steps))))
