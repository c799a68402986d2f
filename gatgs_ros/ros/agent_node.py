"""The ``agent`` executable: one robot's node, namespaced ``/robot_<id>``."""

from __future__ import annotations

import sys

from rclpy.node import Node

from .node_runtime import run_node


class AgentNode(Node):
    """One robot: for now it announces itself and waits for shutdown."""

    def __init__(self):
        super().__init__("agent")
        self.declare_parameter("robot_id", 0)
        robot_id = self.get_parameter("robot_id").value
        self.get_logger().info(f"agent robot_id={robot_id} started")


def main(args=None) -> int:
    """Entry point of ``ros2 run gatgs_ros agent``."""
    return run_node(AgentNode, args=args)


if __name__ == "__main__":
    sys.exit(main())
