"""Send goals to a running fleet from a script, as nav2_simple_commander does for Nav2.

A fleet started in serve mode (``grid_sim --ros-args -p serve:=true``, or
``run_episode.sh --serve``) serves ``/robot_<i>/navigate``
(``gatgs_msgs/action/Navigate``).  :class:`FleetClient` is a small rclpy node that
sends goals to it and waits for them::

    from gatgs_ros.fleet import FleetClient

    with FleetClient() as fleet:
        results = fleet.go({3: (4, 7), 5: (10, 2)})   # robot -> (row, col); waits
        print(results[3].reached, results[3].steps, results[3].message)
        goal = fleet.navigate(1, (0, 0), feedback=print)  # one goal, without waiting
        fleet.cancel(goal)

Importing this module needs no ROS; making a client does (rclpy, gatgs_msgs).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Dict, Mapping, Optional, Sequence, Tuple

Cell = Tuple[int, int]


class FleetError(RuntimeError):
    """The fleet did not answer (no server for the robot, or a timeout)."""


@dataclass(frozen=True)
class Outcome:
    """How one goal ended: reached or not, the steps it took, grid_sim's message."""

    robot: int
    goal: Cell
    reached: bool
    steps: int
    message: str
    status: str  # succeeded, aborted, canceled


@dataclass
class Goal:
    """A goal on its way (what :meth:`FleetClient.navigate` returns)."""

    robot: int
    cell: Cell
    handle: object = None
    result_future: object = None


_STATUS = {4: "succeeded", 5: "canceled", 6: "aborted"}  # action_msgs/GoalStatus


class FleetClient:
    """An rclpy node with one Navigate client per robot it has spoken to."""

    def __init__(self, node_name: str = "fleet_client", server_timeout_s: float = 10.0,
                 args: Optional[Sequence[str]] = None):
        import rclpy  # noqa: PLC0415
        from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415

        # A context of its own: the client neither needs nor disturbs rclpy.init().
        self.context = rclpy.Context()
        rclpy.init(args=args, context=self.context)
        self.node = rclpy.create_node(node_name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.server_timeout_s = float(server_timeout_s)
        self._clients: Dict[int, object] = {}

    def __enter__(self) -> "FleetClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Destroy the node and its context."""
        self.executor.shutdown()
        self.node.destroy_node()
        if self.context.ok():
            self.context.shutdown()

    def _client(self, robot: int):
        from gatgs_msgs.action import Navigate  # noqa: PLC0415
        from rclpy.action import ActionClient  # noqa: PLC0415

        from gatgs_ros.ros import protocol  # noqa: PLC0415

        if robot not in self._clients:
            client = ActionClient(self.node, Navigate, protocol.navigate_action(robot))
            end = time.monotonic() + self.server_timeout_s
            while not client.server_is_ready():
                if time.monotonic() > end:
                    raise FleetError(f"no navigate server for robot {robot} "
                                     f"({protocol.navigate_action(robot)}) after "
                                     f"{self.server_timeout_s:g} s: is grid_sim serving?")
                self.executor.spin_once(timeout_sec=0.05)
            self._clients[robot] = client
        return self._clients[robot]

    def _wait(self, future, timeout_s: Optional[float], what: str):
        end = None if timeout_s is None else time.monotonic() + timeout_s
        while not future.done():
            if end is not None and time.monotonic() > end:
                raise FleetError(f"{what}: no answer within {timeout_s:g} s")
            self.executor.spin_once(timeout_sec=0.05)
        return future.result()

    def navigate(self, robot: int, cell: Cell,
                 feedback: Optional[Callable[[int, object], None]] = None) -> Goal:
        """Send robot ``robot`` to ``cell``; return once grid_sim has answered the goal.

        ``feedback(robot, msg)`` is called with every step's ``Navigate.Feedback``.
        """
        from gatgs_msgs.action import Navigate  # noqa: PLC0415

        client = self._client(robot)
        goal = Navigate.Goal(row=int(cell[0]), col=int(cell[1]))
        on_feedback = None if feedback is None else \
            (lambda msg: feedback(robot, msg.feedback))
        handle = self._wait(client.send_goal_async(goal, feedback_callback=on_feedback),
                            self.server_timeout_s, f"goal for robot {robot}")
        return Goal(robot, (int(cell[0]), int(cell[1])), handle, handle.get_result_async())

    def result(self, goal: Goal, timeout_s: Optional[float] = None) -> Outcome:
        """Wait for ``goal`` to end; return how it ended."""
        if not goal.handle.accepted:
            return Outcome(goal.robot, goal.cell, False, 0, "rejected", "rejected")
        response = self._wait(goal.result_future, timeout_s, f"robot {goal.robot}'s goal")
        r = response.result
        return Outcome(goal.robot, goal.cell, bool(r.reached), int(r.steps), str(r.message),
                       _STATUS.get(int(response.status), str(response.status)))

    def cancel(self, goal: Goal) -> None:
        """Ask grid_sim to cancel ``goal`` (the robot stays where it is)."""
        self._wait(goal.handle.cancel_goal_async(), self.server_timeout_s,
                   f"cancel of robot {goal.robot}'s goal")

    def go(self, goals: Mapping[int, Cell], timeout_s: Optional[float] = None,
           feedback: Optional[Callable[[int, object], None]] = None) -> Dict[int, Outcome]:
        """Send every ``robot: cell`` at once and wait for all of them to end."""
        sent = [self.navigate(robot, cell, feedback) for robot, cell in goals.items()]
        end = None if timeout_s is None else time.monotonic() + timeout_s
        return {g.robot: self.result(g, None if end is None else max(0.0, end - time.monotonic()))
                for g in sent}
