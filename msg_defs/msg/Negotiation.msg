# One message of PIBT negotiated by the robots (gatgs_ros.core.negotiation), under
# grid_sim's arbitration:=negotiated.  On /negotiation (reliable, transient-local):
# every agent process and grid_sim (which counts them by kind) listen; a robot keeps
# what is meant for it and overhears its cluster's hellos and sequence.
# The episode (EpisodeStatus.episode_id) and the step it belongs to.
string episode_id
uint32 step
uint32 sender
uint8 KIND_HELLO=0
uint8 KIND_TURN=1
uint8 KIND_REQUEST=2
uint8 KIND_REPLY=3
uint8 KIND_RESERVE=4
uint8 KIND_PULL=5
uint8 KIND_PROBE=6
uint8 KIND_LEFT=7
uint8 KIND_VIEW=8
# hello: "I am here" (cell, goal, priority below) to the robots the sender senses
# within two moves; turn: "plan now"; request: "leave your cell for me"; reply: the
# answer to a request or a pull; reserve: "I took this cell"; pull: "follow me into
# my cell"; probe: "does this rotation close?"; left: "I left the cell you move into";
# view: "this is the cluster I negotiate in" (its digest, to the robots sensed near).
uint8 kind
# Whom it is for: a hello's and a reservation's are the sender's neighbours.
uint32[] receivers
# turn, request, reply, reserve, pull: the cluster (its first robot in priority order)
# and the message's place in that cluster's one sequence, which every robot of the
# cluster follows in order.
uint32 cluster
uint32 seq
# hello: the sender's cell; request: the asker's cell; reserve: the cell taken; pull:
# the cell to follow into.
int32 row
int32 col
# hello: the sender's goal, steps waited and start (or task) distance, its priority.
int32 goal_row
int32 goal_col
uint32 waiting
uint32 base
# reply: moved (request) or followed (pull).
bool ok
# probe: the robot that sent the probe.
uint32 origin
# view: the digest of the sender's cluster (its robots' hellos), 63 bits.
uint64 view
# HMAC-SHA256 over the fields above with the fleet key (empty without one).
uint8[] signature
