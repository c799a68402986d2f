# The in-process simulator (gatgs_ros.policy.simulator) and collision shielding
# (gatgs_ros.core.shielding).  The grid_sim ROS node reads the same keys.

# Episode time limit = time_limit_factor x the expert's makespan (paper 5.3).
time_limit_factor: 3.0
# When the expert finds no solution within its limits, the limit becomes
# fallback_factor x the largest single-agent shortest-path length (a lower
# bound of the makespan); the result records which limit was used.
fallback_factor: 3.0
# Wall-clock budget of the expert solve that sets the limit, seconds
# (null: config/expert.yaml's ecbs.time_limit_s).
expert_time_limit_s: null

shielding:
  # Which shield makes the robots' moves safe (gatgs_ros.core.arbiter):
  #   pibt: CS-PIBT: each robot's learned action distribution becomes a full
  #         preference order and PIBT resolves conflicts by priority inheritance,
  #         so robots give way instead of deadlocking (the default: robots reach
  #         their goals);
  #   idle: the paper's shield (section 4.6): unsafe moves become "stay"; the
  #         setting of the paper's reproduction (gatgs bench's idle rows).
  shield: pibt
  # idle only: two or more agents that want the same free cell nobody holds:
  #   lowest_id: the lowest agent id moves, the others stay;
  #   all_stay:  all of them stay (Li et al. 2020).
  vertex_tie: lowest_id
  # pibt only: how logits become the order (gatgs_ros.core.preferences):
  #   sorted:  by logit (the first is the arg-max of the moves that stay on free cells);
  #   sampled: drawn without replacement from the softmax at `temperature`,
  #            reproducibly from (seed, robot id, step).
  # Robots in expert mode or at their goal order actions by distance to the goal.
  preferences: sampled
  temperature: 1.0
  seed: 0
  # Each logit is lowered by distance_weight x the change in goal distance of its
  # move before ordering (0 = the policy's logits alone).  The trained nets are
  # confident about their first choice (median gap to the second logit ~12) and
  # poor at ranking the rest, which PIBT falls back on: on held-out cases (seed 7,
  # 30 each of 20x20_10, 28x28_20, 40x40_40) f_v fell from 0.061/0.074/0.082 at 0
  # to 0.03-0.04/0.060/0.072 at 3-5 and stayed flat up to 30.
  distance_weight: 5.0
  # pibt only: PIBT's swap (Okumura, LaCAM*, IJCAI 2023; gatgs_ros.core.pibt): a
  # robot that must pass another in a corridor with no room to pass backs off and
  # pulls the other into its cell, instead of the two pushing each other back and
  # forth until time runs out (false: plain PIBT, as CS-PIBT publishes it).
  swap: true
  # pibt only: PIBT's hindrance (Okumura & Nagai, SoCS 2025; gatgs_ros.core.pibt): of two
  # moves equally far from its goal that a robot's order ranks side by side, it takes
  # the one that stands in fewer unplanned neighbours' way (a cell closer to their
  # goals than their own cells) first (false: the orders as the robots sent them).
  hindrance: true
  # pibt only: who runs PIBT (gatgs_ros.core.arbiter):
  #   central:    one arbiter hears every robot's order and plans everyone (the
  #               in-process simulator, grid_sim);
  #   negotiated: the robots negotiate it among themselves, message by message
  #               (gatgs_ros.core.negotiation, docs/negotiation.md): the same moves,
  #               no central planner.
  arbitration: central

# Check every finished episode with gatgs_ros.core.validate (cheap; a failed
# check is a bug and raises).
validate: true

# torch intra-op threads for `gatgs eval` and the benchmarks (the policy's
# results do not depend on it; on a small shared machine one thread is fastest).
torch_threads: 1
