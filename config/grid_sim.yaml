# The `grid_sim` node: steps the shared grid in lock-step with the agents.
# A ROS 2 params file holding the defaults: every key is a ROS parameter; override
# it with `--ros-args -p key:=value` or a params file of your own
# (`--ros-args --params-file FILE`, same layout: `/**:` or `grid_sim:`, then
# `ros__parameters:`).  A key that is not one of these is refused (exit 2).  The
# time limit rule and shielding come from config/sim.yaml, shared with the
# in-process simulator (`shield` below picks the shield for one run).

/**:
  ros__parameters:
    # The case: map + scen files (agents: how many of the .scen, 0 = all), or a preset
    # of config/cases.yaml with seed and case_index.
    map: ""
    scen: ""
    agents: 0
    preset: ""
    seed: 0
    case_index: 0

    # The robots' sensor [rows, cols]; [] = the FOV of config/policy.yaml.
    fov: []
    # Episode length in steps (the horizon: no expert is solved for it); 0 =
    # config/sim.yaml's rule (3 x the expert makespan).
    time_limit: 0
    # With time_limit 0: the most wall-clock seconds the expert solve for the limit may
    # keep the fleet waiting before step 0; past it the limit falls back to sim.yaml's
    # lower-bound rule (the result's time_limit_source says which).  Dense cases
    # (64 robots on 20x20) can take ECBS a minute and still fail.
    expert_time_limit_s: 5.0
    # Lifelong operation: a robot that reaches its goal takes its next one, from
    # tasks_file (JSON {"goals": [[[row, col], ...], ...]}: per robot its goals in order,
    # the first replacing the case's; see gatgs_ros.core.tasks) or, without one, the
    # seeded task stream of task_seed.  The episode runs time_limit steps (> 0 needed)
    # and the result lists every goal reached and the throughput (goals per step).
    lifelong: false
    tasks_file: ""
    task_seed: 0
    # Serve mode: goals arrive at run time over the action /robot_<i>/navigate
    # (gatgs_msgs/action/Navigate, with feedback every step and cancel); a robot
    # without one stays at its cell and yields.  The case gives the map and the
    # robots' cells (its goals are not used); the fleet runs until stopped (Ctrl-C:
    # exit 0, the result written), or time_limit steps when > 0.
    serve: false
    # The shield that makes the robots' moves safe: idle (the paper's: unsafe moves
    # stay) or pibt (CS-PIBT over the robots' preference orders).  The default is
    # config/sim.yaml's shielding.shield (a test keeps them equal), as are vertex_tie
    # and swap.
    shield: pibt
    # pibt only: who runs PIBT: central (this node hears every robot's order and plans
    # everyone) or negotiated (the robots negotiate it among themselves, message by
    # message, and this node only applies and checks their moves: docs/negotiation.md).
    # The default is config/sim.yaml's shielding.arbitration (a test keeps them equal).
    arbitration: central

    # Wall-clock seconds to wait for a step's actions; a robot that misses it stays
    # that step, is logged, and is not waited for again until it speaks.
    step_deadline_s: 10.0
    # Wait at most this long for every robot's action publisher and sense
    # subscription to be matched before step 0.
    startup_timeout_s: 120.0
    # The rclpy executor: single_threaded (rclpy's classic one) or events
    # (rclpy.experimental.EventsExecutor: no wait set rebuilt on every spin).
    executor: events
    # How often the startup wait checks the graph, and how often the graph is scanned
    # for action topics of robots not in the case.
    graph_poll_s: 0.05
    graph_scan_period_s: 0.5
    # At least this long per step (0 = as fast as the robots decide); for watching.
    step_period_s: 0.0
    # Wait at most this long for the final report round (served counts of the last step).
    final_report_timeout_s: 5.0
    # After the end, stay up at most this long while agents are still connected, so
    # they see the final /episode_status.
    shutdown_linger_s: 5.0

    # Markers on /markers (only built when someone subscribes): the last
    # marker_path_tail cells of each trajectory.
    marker_path_tail: 30
    qos_depth: 10
    # Where to write the result JSON ("" = not written; the summary is logged).  Its
    # folder is made and checked for writing before anything starts.
    result_file: ""

    # The episode id every message carries ("" = a random one); agents bind to one
    # episode (run_episode.sh gives both sides the same fresh id).
    episode_id: ""
    # A file holding the fleet's shared key (>= 16 bytes): every sense, status and
    # action, feature request and reply is then signed (HMAC-SHA256) and unsigned or
    # wrongly signed ones are rejected.  "" = no key.  Give the agents the same file.
    fleet_key_file: ""
    # A robot's request counters for one step may not exceed this many per other
    # robot (retries and exchange rounds included): beyond it the action is rejected
    # as bad_counters.
    max_requests_per_peer: 1000
    # Log a progress line every this many steps (0 = only start and end).
    log_progress_every: 0
    # Rejections logged in full per reason before logging only every log_every-th.
    log_rejections: 5
    log_every: 100
    # Rejected messages kept with their details in the result.
    keep_rejections: 20
    parameter_services: false
