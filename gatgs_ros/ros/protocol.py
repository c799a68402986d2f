"""Topic names, QoS and message conversions shared by ``grid_sim`` and the agents.

One place decides what crosses the wire, so the simulator and every robot agree:

* ``/map`` (``nav_msgs/OccupancyGrid``, reliable + transient-local): the static map,
  sent once; a robot that starts late still gets it.  ROS grids grow upward from
  the origin while our cells are ``(row, col)`` with row 0 at the top, so map row
  ``r`` is grid row ``height - 1 - r`` (RViz shows the map the right way up);
  :func:`grid_to_occupancy` and :func:`occupancy_to_grid` are exact inverses.
* ``/robot_<id>/sense`` and ``/robot_<id>/action`` (reliable, keep-last): the
  lock-step protocol; ``/robot_<id>/get_features``: the feature service.
* ``/episode_status`` (reliable + transient-local), ``/clock``, ``/markers``.
"""

from __future__ import annotations

from typing import Dict, List, Sequence, Tuple

import numpy as np
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

MAP_TOPIC = "/map"
STATUS_TOPIC = "/episode_status"
CLOCK_TOPIC = "/clock"
MARKERS_TOPIC = "/markers"
FRAME_ID = "map"
OCCUPIED, FREE = 100, 0

# Every message kind of the protocol, in the order results list them.
MESSAGE_KINDS = ("map", "sense", "action", "feature_request", "feature_reply",
                 "episode_status", "clock", "markers")


def robot_namespace(robot_id: int) -> str:
    """Return the namespace of robot ``robot_id``'s node and topics."""
    return f"/robot_{int(robot_id)}"


def sense_topic(robot_id: int) -> str:
    """Return the topic where ``grid_sim`` tells the robot what its sensor sees."""
    return f"{robot_namespace(robot_id)}/sense"


def action_topic(robot_id: int) -> str:
    """Return the topic where the robot publishes its action."""
    return f"{robot_namespace(robot_id)}/action"


def features_service(robot_id: int) -> str:
    """Return the name of the robot's feature service."""
    return f"{robot_namespace(robot_id)}/get_features"


def latched_qos(depth: int = 1) -> QoSProfile:
    """Return a reliable, transient-local QoS: late joiners get the last message."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def step_qos(depth: int) -> QoSProfile:
    """Return a reliable, volatile, keep-last QoS: the lock-step sense and action topics."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


# Lean entities.  rclpy rebuilds its wait set from every entity of every node on
# each spin, so with many robots in a process its cost grows with their count:
# the default QoS-event handlers (two waitables per publisher and subscription,
# which only warn about incompatible QoS) and the type-description service of
# each node are left out.
LEAN_NODE_OVERRIDES = [Parameter("start_type_description_service", value=False)]


def lean_sub() -> SubscriptionEventCallbacks:
    """Return subscription event callbacks without rclpy's default handlers."""
    return SubscriptionEventCallbacks(use_default_callbacks=False)


def lean_pub() -> PublisherEventCallbacks:
    """Return publisher event callbacks without rclpy's default handlers."""
    return PublisherEventCallbacks(use_default_callbacks=False)


def grid_to_occupancy(grid: np.ndarray, msg) -> None:
    """Fill ``nav_msgs/OccupancyGrid`` ``msg`` from a ``uint8`` 0/1 grid (1 cell = 1 m)."""
    grid = np.asarray(grid, dtype=np.uint8)
    height, width = grid.shape
    msg.header.frame_id = FRAME_ID
    msg.info.resolution = 1.0
    msg.info.width = int(width)
    msg.info.height = int(height)
    msg.info.origin.orientation.w = 1.0
    flipped = np.flipud(grid).astype(np.int8) * OCCUPIED
    msg.data = flipped.ravel().tolist()


def occupancy_to_grid(msg) -> np.ndarray:
    """Return the ``uint8`` 0/1 grid of an ``OccupancyGrid`` (unknown cells: obstacles)."""
    height, width = int(msg.info.height), int(msg.info.width)
    data = np.asarray(msg.data, dtype=np.int16).reshape(height, width)
    return np.flipud(data != FREE).astype(np.uint8).copy()


def cell_to_xy(cell: Sequence[int], height: int) -> Tuple[float, float]:
    """Return the map-frame centre ``(x, y)`` in metres of grid cell ``(row, col)``."""
    return float(cell[1]) + 0.5, float(height - 1 - cell[0]) + 0.5


def fill_sense(msg, step: int, robot_id: int, cell, fov_window: np.ndarray,
               neighbours: Sequence[Tuple[int, int, int]], deadline_s: float,
               final: bool = False) -> None:
    """Fill a ``RobotSense`` from one robot's sensor reading."""
    msg.step = int(step)
    msg.robot_id = int(robot_id)
    msg.row, msg.col = int(cell[0]), int(cell[1])
    msg.fov_height, msg.fov_width = (int(s) for s in fov_window.shape)
    msg.fov_obstacles = np.asarray(fov_window, dtype=np.uint8).ravel().tolist()
    msg.visible_ids = [int(n[0]) for n in neighbours]
    msg.visible_drow = [int(n[1]) for n in neighbours]
    msg.visible_dcol = [int(n[2]) for n in neighbours]
    msg.deadline_s = float(deadline_s)
    msg.final = bool(final)


def sense_neighbours(msg) -> List[Tuple[int, int, int]]:
    """Return the ``(id, drow, dcol)`` neighbours a ``RobotSense`` reports, ids ascending."""
    return sorted(zip((int(i) for i in msg.visible_ids), (int(r) for r in msg.visible_drow),
                      (int(c) for c in msg.visible_dcol)))


def action_summary(msg) -> Dict[str, object]:
    """Return a plain dict of a ``RobotAction``, for results and logs."""
    return {"step": int(msg.step), "robot_id": int(msg.robot_id), "action": int(msg.action),
            "preferences": [int(a) for a in msg.preferences], "mode": int(msg.mode),
            "received_from": [int(i) for i in msg.received_from],
            "requests_sent": int(msg.requests_sent),
            "requests_failed": int(msg.requests_failed),
            "requests_timed_out": int(msg.requests_timed_out),
            "served_to": [int(i) for i in msg.served_to], "decide_s": float(msg.decide_s),
            "instance_id": str(msg.instance_id)}
