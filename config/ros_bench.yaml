# bench/ros_runtime.py: the ROS runtime against the in-process simulator on the
# same cases.  Each run is one preset with the robots split K per agent process,
# with a model: untrained (below), shipped (the variant's models/<weights>.pt) or a
# checkpoint path.  per_process 1 is one process per robot; run_episode.sh's "auto"
# (one process per core) is 5, 15 and 50 on 2 cores.
runs:
  - {preset: 20x20_10, per_process: [1, 3, 10], model: untrained}
  - {preset: 35x35_30, per_process: [1, 8, 30], model: untrained}
  - {preset: 65x65_100, per_process: [10, 25, 50], model: untrained}
  - {preset: 20x20_10, per_process: [5], model: shipped}
  - {preset: 65x65_100, per_process: [25], model: shipped}
seed: 0
case_index: 0
variant: gat_gs
# Without --model: an untrained net of this seed and gain (gain ~8 makes its
# actions react to neighbours, so the feature exchange is exercised).  It rarely
# reaches its goals, so episodes run to the time limit.
untrained_seed: 0
untrained_gain: 8.0
# Steps per episode; 0 = the episode's own limit (3 x the expert makespan).
time_limit: 0
# The in-process episode is timed this many times (each with a fresh Planner, so
# the same work) and the median steps/s taken: a trained model's episodes are short
# (29 steps at 20x20_10), and one roll-out's rate varies by a factor of two here.
in_process_repeats: 5
# Generous, so no robot misses a step on a loaded machine.
step_deadline_s: 120.0
feature_timeout_s: 60.0
startup_timeout_s: 600.0
# How often the fleet's memory is sampled from /proc.
memory_poll_s: 0.25
# Rounds timed for the floor: one sense out, one action back between two processes
# over loopback on the nodes' executor, nothing computed (the least a lock-step step
# costs); then floor_burst senses out and as many actions back a round (the least a
# step of that many robots costs).
floor_rounds: 300
floor_burst: 10
