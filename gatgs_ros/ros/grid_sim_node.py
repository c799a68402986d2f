"""The ``grid_sim`` executable: steps the shared grid and counts messages."""

from __future__ import annotations

import sys

from rclpy.node import Node

from .node_runtime import run_node


class GridSimNode(Node):
    """The shared world: for now it announces itself and waits for shutdown."""

    def __init__(self):
        super().__init__("grid_sim")
        self.get_logger().info("grid_sim started")


def main(args=None) -> int:
    """Entry point of ``ros2 run gatgs_ros grid_sim``."""
    return run_node(GridSimNode, args=args)


if __name__ == "__main__":
    sys.exit(main())
