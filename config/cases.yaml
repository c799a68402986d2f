# Random maps and cases (paper section 5.1, Table 1).
#
# Every map of Table 1 has obstacle density 0.1: round(0.1 * h * w) obstacles,
# e.g. 40 on a 20x20 map.  A preset may override the density with its own
# `density` key.
obstacle_density: 0.1

# How many draws generate_cases may spend per wanted case before it gives up
# (a draw is rejected when it duplicates an earlier case).
max_draws_per_case: 10

# Defaults of `gatgs cases`.
cli:
  count: 100
  seed: 0
  index_file: index.json
  file_stem: "case_{index:04d}"

# Table 1: category 1 keeps the robot density of the training set (10 robots on
# 20x20), category 2 varies it on 50x50.  50x50_100 is an extra step beyond the
# paper's ladder.
presets:
  20x20_10: {height: 20, width: 20, num_agents: 10}
  28x28_20: {height: 28, width: 28, num_agents: 20}
  35x35_30: {height: 35, width: 35, num_agents: 30}
  40x40_40: {height: 40, width: 40, num_agents: 40}
  45x45_50: {height: 45, width: 45, num_agents: 50}
  65x65_100: {height: 65, width: 65, num_agents: 100}
  50x50_10: {height: 50, width: 50, num_agents: 10}
  50x50_20: {height: 50, width: 50, num_agents: 20}
  50x50_30: {height: 50, width: 50, num_agents: 30}
  50x50_40: {height: 50, width: 50, num_agents: 40}
  50x50_50: {height: 50, width: 50, num_agents: 50}
  50x50_60: {height: 50, width: 50, num_agents: 60}
  50x50_100: {height: 50, width: 50, num_agents: 100}

  # Dense fleets (PIBT's livelocks; evaluated with a fixed horizon of 128 steps):
  # `map` names a layout of gatgs_ros.core.maps instead of scattered obstacles.
  # A 2-wide-corridor maze of 20x20 (about 200 free cells) and a 33x46 warehouse of
  # 2x4 shelves between 2-wide aisles (1,126 free cells of 1,518).
  dense_20x20_48: {height: 20, width: 20, num_agents: 48}
  dense_20x20_64: {height: 20, width: 20, num_agents: 64}
  dense_maze2_20x20_64: {height: 20, width: 20, num_agents: 64, map: maze2}
  dense_warehouse_130: {height: 33, width: 46, num_agents: 130, map: warehouse}
  dense_warehouse_190: {height: 33, width: 46, num_agents: 190, map: warehouse}

  # Lifelong fleets (`gatgs bench --lifelong`: throughput against fleet size, 256
  # steps): random 20x20 maps with 8-64 robots (48 and 64 are the dense presets), and
  # the warehouse with 130.
  random_20x20_8: {height: 20, width: 20, num_agents: 8}
  random_20x20_16: {height: 20, width: 20, num_agents: 16}
  random_20x20_32: {height: 20, width: 20, num_agents: 32}

category_1: [20x20_10, 28x28_20, 35x35_30, 40x40_40, 45x45_50, 65x65_100]
category_2: [50x50_10, 50x50_20, 50x50_30, 50x50_40, 50x50_50, 50x50_60, 50x50_100]
dense: [dense_20x20_48, dense_20x20_64, dense_maze2_20x20_64, dense_warehouse_130,
        dense_warehouse_190]
lifelong: [random_20x20_8, random_20x20_16, random_20x20_32, dense_20x20_48, dense_20x20_64,
           dense_warehouse_130]
