# A robot's decision for one step and what it spent on communication.
# Published by each agent on /robot_<id>/action (reliable).
# The episode the robot is bound to (grid_sim's EpisodeStatus.episode_id).
string episode_id
uint32 step
uint32 robot_id
# 0 up, 1 down, 2 left, 3 right, 4 stay (gatgs_ros.core.grid): the robot's own
# choice, what grid_sim's idle shield uses.
uint8 action
# The robot's full order of the five actions, best first: what grid_sim's pibt
# shield uses (empty: the robot may only take `action`).
uint8[] preferences
# How the robot decided: the policy, the expert's static path (strategy switching),
# or the rule of the pibt baseline (variant:=pibt: goal distance, nothing learned).
uint8 MODE_LEARNED=0
uint8 MODE_EXPERT=1
uint8 MODE_RULE=2
uint8 mode
# Ids whose features this robot requested and received for this step, one entry per
# feature: the transfers j -> i of the paper's communication count (the GNN
# baseline's exchange rounds repeat an id once per round).
uint32[] received_from
# Feature requests sent for this step, and how many of them failed (refused with
# ok=false, or dropped after the request timeout; the timed-out ones are a subset).
uint32 requests_sent
uint32 requests_failed
uint32 requests_timed_out
# Requesters this robot served features to for step - 1, one entry per feature.
# Reported one step late: only once the next step's sense has arrived can no
# request for step - 1 be served any more.
uint32[] served_to
# Seconds from the sense message to this action, as the robot measured them.
float32 decide_s
# Identifies one agent process instance, so a second node claiming the id is caught.
string instance_id
# Messages this robot has rejected so far in the episode (senses, statuses, feature
# requests and replies that failed its checks), as the robot counts them.
uint32 rejected
# HMAC-SHA256 over the fields above with the fleet key (empty without one).
uint8[] signature
