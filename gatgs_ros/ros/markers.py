"""The episode as ``visualization_msgs/MarkerArray``, for RViz or Foxglove.

Three namespaces in the ``map`` frame (cells are 1 m, see :mod:`.protocol`): the
robots as one sphere list, the goals as one cube list (same colour per robot),
and one line strip per robot with the tail of its trajectory.
"""

from __future__ import annotations

import colorsys
from typing import Sequence

from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from .protocol import FRAME_ID, cell_to_xy

ROBOT_Z, GOAL_Z, PATH_Z = 0.5, 0.1, 0.3
ROBOT_SIZE, GOAL_SIZE, PATH_WIDTH = 0.8, 0.5, 0.1


def robot_colour(robot: int, count: int, alpha: float = 1.0) -> ColorRGBA:
    """Return a colour per robot, spread around the hue circle."""
    r, g, b = colorsys.hsv_to_rgb((robot / max(count, 1)) % 1.0, 0.85, 0.95)
    return ColorRGBA(r=r, g=g, b=b, a=alpha)


def _point(cell, height: int, z: float) -> Point:
    x, y = cell_to_xy(cell, height)
    return Point(x=x, y=y, z=z)


def _marker(ns: str, ident: int, kind: int, stamp, size: float) -> Marker:
    m = Marker()
    m.header.frame_id = FRAME_ID
    m.header.stamp = stamp
    m.ns, m.id, m.type, m.action = ns, ident, kind, Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = size
    return m


def episode_markers(positions: Sequence, goals: Sequence, trajectories: Sequence,
                    height: int, stamp, tail: int) -> MarkerArray:
    """Build the robots, goals and trajectory tails of the current state."""
    n = len(positions)
    colours = [robot_colour(i, n) for i in range(n)]
    robots = _marker("robots", 0, Marker.SPHERE_LIST, stamp, ROBOT_SIZE)
    robots.points = [_point(p, height, ROBOT_Z) for p in positions]
    robots.colors = colours
    goal_marks = _marker("goals", 0, Marker.CUBE_LIST, stamp, GOAL_SIZE)
    goal_marks.points = [_point(g, height, GOAL_Z) for g in goals]
    goal_marks.colors = colours
    out = MarkerArray(markers=[robots, goal_marks])
    for i, path in enumerate(trajectories):
        strip = _marker("paths", i, Marker.LINE_STRIP, stamp, PATH_WIDTH)
        strip.color = colours[i]
        strip.points = [_point(c, height, PATH_Z) for c in path[-max(tail, 2):]]
        out.markers.append(strip)
    return out
