# A robot's decision for one step and what it spent on communication.
# Published by each agent on /robot_<id>/action.
uint32 step
uint32 robot_id
# 0 up, 1 down, 2 left, 3 right, 4 stay (gatgs_ros.core.grid).
uint8 action
uint8 MODE_LEARNED=0
uint8 MODE_EXPERT=1
uint8 mode
# Ids whose features this robot requested and received this step.
uint32[] received_from
# Requests sent that timed out or were refused.
uint32 requests_failed
# Requests this robot served for others during this step.
uint32 requests_served
# Identifies one agent process instance, so a second node claiming the id is caught.
string instance_id
