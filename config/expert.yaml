# The centralized experts: ECBS (the paper's expert, section 4.6) and plain CBS
# (the optimal solver the tests and the benchmark compare ECBS against).

ecbs:
  # Suboptimality bound: sum of costs <= w * optimum.  1.1 as in the reference
  # implementation the paper uses.
  w: 1.1
  # Wall-clock budget of one solve, seconds.
  time_limit_s: 60.0
  # High-level (constraint tree) nodes expanded before giving up.
  node_limit: 200000
  # Low-level expansions between two looks at the clock.
  clock_check_every: 512

cbs:
  time_limit_s: 60.0
  node_limit: 100000
  clock_check_every: 512

# bench/expert.py defaults.
bench:
  cases: 20
  seed: 0
  # Presets small enough for plain CBS to give the optimum for the ratio.
  optimal_presets: [20x20_10]
  optimal_time_limit_s: 10.0
