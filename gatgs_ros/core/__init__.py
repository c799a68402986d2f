"""Pure-Python MAPF engine: nothing in this package imports ROS or torch."""
