# The `agent` node: one robot (robot_id) or several sharing one process (robot_ids).
# A ROS 2 params file holding the defaults: every key is a ROS parameter; override
# it with `--ros-args -p key:=value` or a params file of your own
# (`--ros-args --params-file FILE`, same layout).  Target `/**:` there: the process
# reads its settings once, on a launcher node of its own (`agent_launcher_<pid>`),
# and they apply to every robot it runs.  A key that is not one of these is
# refused (exit 2).

/**:
  ros__parameters:
    # Which robot(s) this process runs.  robot_ids (non-empty) wins over robot_id.
    robot_id: -1
    robot_ids: []

    # The policy: a variant of config/policy.yaml and its weights.  model: a checkpoint
    # path; "" = the shipped <share>/models/<weights>.pt of the variant; "untrained" =
    # reproducible random weights (untrained_seed; untrained_gain scales them, ~8 makes
    # a random policy react to its neighbours), for smoke tests only.  variant: pibt is
    # the non-learned baseline: goal-distance orders under grid_sim's pibt shield, no
    # model (model stays ""), no feature exchange.
    variant: gat_gs
    model: ""
    # How the robot runs the policy (the same decisions, bit for bit, either way):
    # numpy = the checkpoint's torch-free export (model:=FILE.npz, or the .npz beside
    # the .pt, made from its very bytes by `gatgs export`): torch is never imported;
    # torch = the .pt through torch; auto = numpy where the export is there, else torch.
    inference: auto
    untrained_seed: 0
    untrained_gain: 1.0
    # The FOV [rows, cols] the robot's sensor has; [] = the checkpoint's.  A FOV the
    # checkpoint was not trained for is refused at startup.
    fov: []

    # How the policy's logits become the full action order sent with each action (what
    # grid_sim's pibt shield uses): sorted | sampled, the softmax temperature (> 0), the
    # seed of the draws and the weight of the goal-distance prior (>= 0).  The defaults
    # are config/sim.yaml's shielding section (the in-process simulator's; a test keeps
    # them equal).
    preferences: sampled
    temperature: 1.0
    preference_seed: 0
    distance_weight: 5.0

    # The robot's task.  goal: [row, col] (single robot only); [] = read this robot's
    # goal from the case (map + scen files, or preset + seed + case_index), as a robot
    # is handed its task.  Nothing else of the case is kept.
    goal: []
    map: ""
    scen: ""
    agents: 0
    preset: ""
    seed: 0
    case_index: 0

    # Feature exchange.  A request (including waiting for the peer's service to be
    # discovered) not answered within feature_timeout_s is dropped and counted, and
    # the robot decides without it.  A request for a step this robot has not reached
    # yet waits at most as long.
    feature_timeout_s: 5.0
    # A request unanswered this long is sent again (a reply can be lost while a new
    # client and its server are still discovering each other); the server counts a
    # requester once per step.
    feature_retry_s: 1.0
    # Until a peer has answered this process once, its requests are sent again after
    # this instead: that lost reply (a client just made) would otherwise hold the
    # first steps up for feature_retry_s.
    feature_first_retry_s: 0.1
    # How often a pending request checks whether the peer's service is discovered.
    service_poll_s: 0.005

    # Negotiated arbitration (grid_sim's arbitration:=negotiated; gatgs_ros.ros.negotiation_peer):
    # the longest a robot waits for its neighbours' hellos, a reply to a request, or the
    # word that the robot ahead of it left; past it the neighbour counts as unable to
    # move (or the robot stays this step).
    negotiation_timeout_s: 2.0
    # Which feature clients a robot creates before it needs them, so that discovery is
    # done by the first request (a request to an undiscovered service waits for it):
    # all = of every robot of the episode, once bound to it (before step 0; the robots
    # of a process share them, so N - 1 per process); visible = of every robot seen in
    # the FOV, after the step's action (fewer clients on fleets of many one-robot
    # processes); none = only when a request needs one.
    preconnect: all
    # How an asked-for embedding reaches its asker: service = inside the feature
    # service's reply (to the asker alone); topic = the reply only says yes, and the
    # robot publishes the value once per step and round on its own topic
    # /robot_<id>/embedding (gatgs_msgs/msg/Embedding), which the askers subscribe to.
    # Who asks whom, the trajectories and the counts are the same either way.
    embedding_transport: service

    # The episode to bind to ("" = the first running episode whose case digest is
    # this robot's case's, or the first running one for a robot given only a goal).
    episode_id: ""
    # The fleet's key file (the same as grid_sim's): the robot then signs what it sends
    # and rejects what is unsigned or wrongly signed.  "" = no key.
    fleet_key_file: ""

    # Queue depth of the sense/action topics.
    qos_depth: 10
    # The rclpy executor: single_threaded (rclpy's classic one) or events
    # (rclpy.experimental.EventsExecutor: no wait set rebuilt on every spin).
    executor: events
    # Threads the policy's math may use in this process: numpy's BLAS, and torch's
    # with inference torch (many agents share few cores: more threads only spin).
    math_threads: 1
    # Leave when /episode_status says the episode ended.
    exit_on_episode_end: true
    # The standard parameter services of every node (12 DDS endpoints each); off by
    # default, since with 100 robots they only slow discovery down.
    parameter_services: false
