# What one robot's sensor reports at the start of a step: nothing beyond its FOV.
# Published by grid_sim on /robot_<id>/sense (reliable).  Cells are (row, col), row 0
# at the top, as in gatgs_ros.core.grid.
# The episode (EpisodeStatus.episode_id).
string episode_id
uint32 step
uint32 robot_id
int32 row
int32 col
# The robot's goal now: the case's, or in a lifelong episode the task it works on
# (a robot that reaches its goal gets the next one in the following sense).
int32 goal_row
int32 goal_col
# The field of view, fov_height x fov_width, row-major, centred on the robot:
# 0 free, 1 obstacle or off the map.  The robot's obstacle channel is this window.
uint16 fov_height
uint16 fov_width
uint8[] fov_obstacles
# Robots the FOV sees (the robot itself excluded), ids ascending, with their offsets
# (row, col) from this robot.
uint32[] visible_ids
int32[] visible_drow
int32[] visible_dcol
# Under negotiated arbitration with swap: the dead ends where a robot stands on its
# goal (cells, row and col), the walls of PIBT's swap walks; a map update, since they
# can lie beyond every robot's view (empty otherwise).
int32[] parked_rows
int32[] parked_cols
# Wall-clock time the simulator waits for this step's action, in seconds.
float64 deadline_s
# True on the round after the episode ended: the robot decides nothing and only
# reports what it served for the previous step (the counts cross-check).
bool final
# HMAC-SHA256 over the fields above with the fleet key (empty without one).
uint8[] signature
