"""GAT-GS: decentralized multi-robot path planning on ROS 2 Jazzy.

``gatgs_ros.core`` is pure Python (no ROS, no torch): grids, cases, A*, ECBS,
validation and metrics.  ``gatgs_ros.policy`` adds the torch policy and the
in-process simulator; ``gatgs_ros.ros`` is the thin rclpy layer.
"""

__version__ = "0.1.0"
