# The GAT-GS policy (paper sections 4.2-4.7, 5.1) and its variants (5.3).
#
# Every size and threshold of the policy lives here; gatgs_ros.policy reads it
# through gatgs_ros.policy.variants.load_variant.  A variant's own `model:` key
# is merged over the shared `model:` section below.

model:
  observation:
    # Field of view r_h x r_w (rows x columns), centred on the agent: both odd.
    fov: [7, 7]
  cnn:
    # Three Conv2d-BatchNorm2d-ReLU-MaxPool modules (section 4.3).
    channels: [32, 32, 64]
    kernel_size: 3
    stride: 1
    # The paper (5.1) says "no padding", but a 7x7 input cannot survive three
    # unpadded 3x3 convolutions and three poolings (7 -> 5 -> 2 -> 0).  We pad
    # by 1 (each convolution keeps the size) and pool with kernel 2, stride 2
    # and ceil_mode, so 7 -> 4 -> 2 -> 1: the last module leaves 64 x 1 x 1.
    padding: 1
    pool_kernel: 2
    pool_ceil_mode: true
    # H: the shared feature each agent computes and sends to its neighbours.
    features: 64
  gat:
    # One graph-attention layer, K heads of H' features (section 4.4.2).
    # heads * head_features must equal cnn.features so that "skipping the
    # aggregation layer" (4.4.1) means feeding the H-dim CNN feature straight
    # into the same MLP.
    heads: 4
    head_features: 16
    leaky_relu_slope: 0.2
  graph_filter:
    # GNN baseline (Li et al. 2020): K exchange rounds (taps) of the
    # row-normalised adjacency, y = relu(sum_k A_k x^(k)), k = 0..taps.
    taps: 3
    features: 64
  magat:
    # MAGAT-B baseline (Li et al. 2021): key-query attention, 4 heads, a
    # 32-feature bottleneck (heads * head_features), the CNN feature
    # concatenated with the attention output before the MLP.
    heads: 4
    head_features: 8
  mlp:
    # Hidden sizes of the action output layer; the output is 5 logits.
    hidden: [128]

# Strategy switching (section 4.7).
switching:
  # A local trap is a cell whose visit count exceeds delta (the delta+1-th visit).
  delta: 4
  # Expert steps along the static A* path before handing back, at most; the
  # expert also hands back when the agent reaches the boundary of the FOV it
  # had at the trigger cell.  eta = the FOV half-width, so on a straight path
  # both conditions coincide.
  eta: 3
  # The way expert mode follows: static_path (the paper's: the static A* path)
  # or fov_detour (not in the paper: the shortest way around the robots in the
  # FOV, the rest of the way by the static map).  A variant may override any
  # key here under its own switching:.
  route: static_path

# Batch-invariant ("exact") inference, see gatgs_ros/policy/exact.py.
exact:
  # Bits of a float64 significand one exact dot product may use (53 exist;
  # the engine keeps one more as headroom).
  budget_bits: 52
  # Significant bits of the rounded weights, relative to each layer's largest
  # weight (24 = float32's precision).
  weight_bits: 24
  # Significant bits of the CNN feature (and GNN messages) relative to its own
  # largest entry: 24 makes every feature exactly a float32, so it can travel
  # in a float32[] message.
  feature_bits: 24
  # 2: every input vector is split into two exactly-summed parts (~40 bits
  # instead of ~20; twice the products).  1: one part.
  input_terms: 2
  # Grid of the attention weights alpha in [0, 1]: 2^-alpha_bits.
  alpha_bits: 24
  # Grid of the un-normalised softmax terms exp(e - max) in [0, 1].
  softmax_bits: 40
  # exp() inputs are clamped to [-exp_clamp, 0]; exp(-50) is far below the
  # softmax grid.
  exp_clamp: 50.0

inference:
  # Features of this many distinct observations are kept per policy (a pure
  # function of the observation, so this changes no result; 0 turns it off).
  embedding_cache: 20000

# Defaults of `gatgs eval` and the untrained smoke-test models.
eval:
  variants: [gat_gs]
  # Folder (under the share folder) where shipped checkpoints live, one
  # <weights>.pt per variant.
  models_dir: models
  progress: true

# The variants of section 5.3.  Flags:
#   use_path_channel: channel 3 holds the static A* path (false: left empty)
#   selection: quadrant_counterfactual (4.4.1) | quadrants (4.4.1's first step
#     only: every agent in Q'_i is requested) | all_fov | comm_range
#   quadrants_from: goal_and_path | goal  (quadrant rule inputs)
#   strategy_switch: section 4.7 on/off
#   aggregator: gat | graph_filter | magat
#   comm_range: Euclidean radius in cells for selection comm_range (must lie
#     inside the FOV: agents only know who they see)
#   weights: which trained checkpoint the variant uses (variants that differ
#     only at inference share one)
#   switching: (optional) keys of the switching section above, for this variant
# Each ablation removes one component: GAT-S keeps the strategy switch (only
# the static-path channel and its quadrants go), GAT-G keeps path channel and
# switch.  The published baselines (GNN, MAGAT-B) have neither path channel
# nor switch; their observation keeps the same four channels, channel 3 empty.
# GAT-GQ is not in the paper: GAT-GS without the counterfactual test, measured
# because that test, not the quadrants, is where GAT-GS loses GAT-G's success.
# GAT-GS-D is not in the paper either: GAT-GS whose expert mode walks around
# the robots it sees (switching route fov_detour) instead of into them.
variants:
  gat_gs:
    use_path_channel: true
    selection: quadrant_counterfactual
    quadrants_from: goal_and_path
    strategy_switch: true
    aggregator: gat
    weights: gat_gs
  gat_s:
    use_path_channel: false
    selection: quadrant_counterfactual
    quadrants_from: goal
    strategy_switch: true
    aggregator: gat
    weights: gat_s
  gat_g:
    use_path_channel: true
    selection: all_fov
    quadrants_from: goal_and_path
    strategy_switch: true
    aggregator: gat
    weights: gat_g
  gat_gq:
    use_path_channel: true
    selection: quadrants
    quadrants_from: goal_and_path
    strategy_switch: true
    aggregator: gat
    weights: gat_g
  gat_gs_detour:
    use_path_channel: true
    selection: quadrant_counterfactual
    quadrants_from: goal_and_path
    strategy_switch: true
    aggregator: gat
    weights: gat_gs
    switching:
      route: fov_detour
  gat_gs_nos:
    use_path_channel: true
    selection: quadrant_counterfactual
    quadrants_from: goal_and_path
    strategy_switch: false
    aggregator: gat
    weights: gat_gs
  gnn:
    use_path_channel: false
    selection: comm_range
    quadrants_from: goal
    comm_range: 3
    strategy_switch: false
    aggregator: graph_filter
    weights: gnn
  magat_b:
    use_path_channel: false
    selection: comm_range
    quadrants_from: goal
    comm_range: 3
    strategy_switch: false
    aggregator: magat
    weights: magat_b
