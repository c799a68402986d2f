"""The thin ROS 2 layer: nodes translate messages and call :mod:`gatgs_ros.core`/policy."""
