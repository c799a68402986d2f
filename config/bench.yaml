# `gatgs bench` and `gatgs render`: reproduce section 5 of the paper.
#
# Every default of gatgs_ros.evaluation lives here.  The CLI flags override the
# first block; the rest is presentation and the paper's reference numbers.

# Presets of config/cases.yaml, or the group names category_1 / category_2
# (Table 1; category_2 includes 50x50_100, the extra row of Table 2).
presets: [category_1, category_2]
# Cases per preset: case i is generate_cases(preset, cases, seed)[i], so the
# first N cases of a bigger run are the cases of a smaller one (and of
# `gatgs cases --preset P --seed S`).  The paper uses 1000.
cases: 100
seed: 0
# Episode time limit = time_limit_factor x the ECBS expert's makespan (5.3), or a
# fixed horizon of that many steps for every episode (null: the factor's rule).
time_limit_factor: 3
horizon: null
# Solve every case with the ECBS expert (the reference of f_v and of the limit);
# false: no expert row and no f_v, every case scored (needs a horizon, or the
# fallback rule of config/sim.yaml sets the limit).
expert: true
# The learned methods of section 5.3 (and GAT-GQ, an extension), in the order
# tables and legends list them (variants of config/policy.yaml).  The expert row
# is always added.
methods: [gat_gs, gat_s, gat_g, gat_gs_nos, gat_gq, gnn, magat_b]
# The shields every learned method runs under (config/sim.yaml, gatgs_ros.core.arbiter):
# idle (the paper's: its rows keep the method's name and reproduce the paper),
# pibt (CS-PIBT with sim.yaml's swap and hindrance settings: rows named
# <method>+pibt), noswap (plain PIBT, neither swap nor hindrance: <method>+noswap) and
# nohindrance (swap without hindrance: <method>+nohindrance).  Each PIBT shield adds the
# non-learned baseline row under it: `pibt` (PIBT, distance-to-goal preferences),
# `pibt+noswap`, `pibt+nohindrance`.
shields: [idle, pibt]
# `gatgs bench --dense`: dense fleets, where plain PIBT livelocks in corridors, run
# as MAPF benchmarks run them: a fixed horizon, no expert (ECBS rarely solves 64
# robots on 20x20 in time), success and sum of costs over its lower bound.  The
# flags override these as they override the keys above.
dense:
  presets: [dense]
  methods: [gat_gs, gat_g]
  shields: [pibt, noswap]
  cases: 50
  seed: 0
  horizon: 128
  expert: false
# `gatgs bench --lifelong`: lifelong operation, as lifelong MAPF benchmarks measure
# it: every robot that reaches its goal takes its next one (the seeded task stream
# of task_seed, gatgs_ros.core.tasks) for a fixed horizon; scored by throughput,
# goals reached per step, against the fleet size.
lifelong:
  presets: [lifelong]
  methods: [gat_gs]
  shields: [pibt, nohindrance]
  cases: 20
  seed: 0
  horizon: 256
  expert: false
  task_seed: 0
# The task stream's seed of every run (null: one-shot episodes; the lifelong
# section sets one).
task_seed: null
# Parallel workers; 0 = every CPU core.
workers: 0
# Seed of the random weights of --untrained (smoke runs only).
untrained_seed: 0
# Wall-clock budget of one expert solve, seconds (null: config/expert.yaml).
# The node limit of config/expert.yaml applies as well.
expert_time_limit_s: null
progress: true

# Two-sided confidence level of the success-rate interval (Wilson score).
confidence: 0.95

# The name of the reference row and the label of every method.
expert_method: expert
labels:
  expert: ECBS (expert)
  gat_gs: GAT-GS
  gat_s: GAT-S
  gat_g: GAT-G
  gat_gs_nos: GAT-GS-noS
  gat_gq: GAT-GQ
  gat_gs_detour: GAT-GS-D
  gnn: GNN
  magat_b: MAGAT-B
  pibt: PIBT (no learning)
  pibt+noswap: PIBT without swap or hindrance (no learning)
  pibt+nohindrance: PIBT without hindrance (no learning)
# A row <method>+<shield> is labelled "<method's label> + <shield's label>".
shield_labels:
  pibt: CS-PIBT
  noswap: CS-PIBT without swap or hindrance
  nohindrance: CS-PIBT without hindrance

# Files of a results folder.
files:
  manifest: bench.json
  experts: experts.jsonl
  cases: cases.jsonl
  episodes: episodes.jsonl
  summary: summary.csv
  lifelong: lifelong.csv
  throughput: throughput.png
  table2: table2.md
  report: report.md
  fig7: fig7.png
  fig7_panels:
    success_cat1: fig7_success_cat1.png
    success_cat2: fig7_success_cat2.png
    fv_cat1: fig7_fv_cat1.png
    fv_cat2: fig7_fv_cat2.png

# Decimals of every number in summary.csv, table2.md and report.md (the report
# prints the CSV's strings, so both always agree).
decimals:
  rate: 3
  flowtime_variation: 4
  communication: 1
  ratio: 3
  makespan: 1
  wall_s: 2

figures:
  dpi: 120
  panel_size: [6.6, 3.6]
  # The success rate's confidence interval is drawn as error bars; the methods
  # are shifted sideways by `dodge` (x units: one preset = 1) so they stay apart.
  dodge: 0.06
  capsize: 2
  marker_size: 4
  reference_style: {color: "0.4", linestyle: "--", linewidth: 1.0}

# The paper's numbers (section 5.4, Table 2) that report.md sets ours beside.
paper:
  method: gat_gs
  baseline: gat_g
  # 5.4.1: "approximately 95%" success and f_v "consistently below 0.065" on
  # every category 1 preset.
  category_1_success: 0.95
  category_1_fv_max: 0.065
  # 5.4.1: "over 93%" success and f_v "around 0.1" on the highest robot density
  # of category 2 (50x50 with 60 robots, the last row of Table 1).
  category_2_highest: 50x50_60
  category_2_success_min: 0.93
  category_2_fv: 0.1
  # 5.4.2: GAT-GS communicates "an average of 70%" less than GAT-G.
  communication_reduction: 0.70
  # Table 2: communication frequency per case, 50x50 maps.
  table2:
    50x50_20: {gat_gs: 1155.3, gat_g: 4860.9}
    50x50_30: {gat_gs: 2224.6, gat_g: 8139.3}
    50x50_40: {gat_gs: 3835.9, gat_g: 12141.1}
    50x50_50: {gat_gs: 5742.2, gat_g: 16624.6}
    50x50_60: {gat_gs: 8217.4, gat_g: 21723.4}
    50x50_100: {gat_gs: 18397.1, gat_g: 45834.7}

render:
  # Milliseconds per GIF frame (one frame per time step), and the last frame's hold.
  frame_ms: 200
  last_frame_ms: 1500
  # Figure size is cell_inches per cell, clipped to [min_inches, max_inches].
  cell_inches: 0.25
  min_inches: 4.0
  max_inches: 8.0
  dpi: 80
  # Agent marker diameter as a fraction of a cell, goal marker too.
  agent_size: 0.8
  goal_size: 0.7
  obstacle_color: "0.25"
  free_color: "1.0"
  colormap: hsv
  # Width of a path line in the final-paths PNG, points.
  path_width: 1.5
