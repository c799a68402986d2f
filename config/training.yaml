# Expert datasets and imitation learning (paper sections 4.6 and 5.1).
#
# `gatgs dataset` reads `dataset:`, `gatgs train` reads `train:`.  Both pick a
# preset (quick | default | paper) whose keys are merged over the section's
# shared keys; command-line flags override single keys.

dataset:
  # Map and team: one row of config/cases.yaml's presets (20x20, 10 agents,
  # obstacle density 0.1 as in section 5.1).
  case_preset: 20x20_10
  seed: 0
  # Split BY MAP (5.1: 70% training, 15% validation, 15% test maps).
  split: {train: 0.7, validation: 0.15, test: 0.15}
  # Worker processes for the expert solves (null: every CPU core).  The result
  # does not depend on it: each map is drawn from its own seed (seed, map index).
  workers: null
  # Limits of one ECBS solve; a case it cannot solve is stored as unsolved
  # (with the reason), counted in the summary and never trained on.  The node
  # limit (high-level nodes) is the one that binds, so a dataset regenerated on
  # another machine is the same: the hardest of the paper preset's 30 000 cases
  # needs 190 (7.7 s here), every other fewer than 30.  The wall-clock limit is
  # a safety net far above it (null node limit: the clock alone, as before).
  expert_time_limit_s: 120.0
  expert_node_limit: 250
  progress: true
  presets:
    # A few seconds: the tests.
    quick: {maps: 6, cases_per_map: 4}
    # What this 2-core machine generates in well under a minute and trains on
    # in about an hour (3000 cases, ~2100 of them on training maps).
    default: {maps: 100, cases_per_map: 30}
    # The paper (5.1): 500 maps x 60 cases.
    paper: {maps: 500, cases_per_map: 60}

train:
  seed: 0
  # torch intra-op threads per training process (1: two trainings share the
  # two cores of this machine without fighting).
  threads: 1
  # Where the net trains: cpu, or cuda[:N] when a GPU is at hand.  The rollouts
  # of the online expert and validation run on the CPU in any case (the
  # simulator's exact engine), and checkpoints always load on a CPU.  Not part
  # of a run's identity: a run can move between devices (it then continues,
  # though not bit for bit as it would have on the first device).
  device: cpu
  # Processes that build the training samples (observations) from the expert
  # trajectories when a run starts, map by map (null: one per CPU core; 1: in
  # the training process; datasets under 20k team steps always use 1).  The
  # samples do not depend on it.
  workers: null
  # Adam (beta1 = 0.9 is "momentum 0.9" of 5.1), learning rate halved at the
  # listed epochs.
  lr: 1.0e-4
  betas: [0.9, 0.999]
  lr_milestones: [200, 400]
  lr_gamma: 0.5
  # Team steps (one time step of one case: all M agents) per minibatch.
  batch_team_steps: 64
  # Weight of an auxiliary cross-entropy on the MLP applied to the CNN feature
  # with the aggregation skipped (the "temporary actions" of 4.4.1 that choose
  # whom GAT-GS/GAT-S ask).  0 = the paper's loss alone.  The paper never trains
  # that path, so its temporary actions come from inputs the MLP never saw.
  skip_loss_weight: 0.0
  # Weight of the selection loss (not in the paper; GAT-GS/GAT-S with
  # request_sets: candidates): for every quadrant candidate j of a deciding
  # agent i, the target is whether the net's action for i changes when i hears
  # every candidate but j; the loss is the binary cross-entropy of the
  # probability that the temporary actions of o_i and o_{i,-j} agree.  So the
  # request-reply test of 4.4.1 (unchanged at inference) learns to ask the
  # neighbours whose feature would change the action.  0 = off (the paper).
  selection_loss_weight: 0.0
  # The share of that loss carried by the candidates that matter (~4% of them
  # on the 20x20/10 data; a missed one costs more than a request too many).
  selection_positive_share: 0.9
  # Whom a GAT-GS / GAT-S agent hears in training (other variants: ignored).
  #   selection:  S_i chosen with the current net, exactly as at inference.
  #   candidates: every quadrant agent N'_i (the request-reply filter of 4.4.1
  #               applies at inference only), so the GAT learns to use
  #               neighbours even while the temporary actions rarely ask for one.
  request_sets: selection
  # Which agents of a team step go through the net in training:
  #   needed: those that decide and those they hear (GNN: through its relays);
  #           the rest change no deciding agent's logits, only BatchNorm's
  #           batch statistics, and cost about a third of the work.
  #   all:    every agent of the team step (how the runs before this key were
  #           trained; their training_state resumes with it).
  batch_agents: needed
  # Data augmentation: none (the paper), or symmetries: each epoch every team
  # step is seen under one of the grid's 8 rotations/mirrors (4 for a
  # non-square FOV), drawn from (seed, epoch), expert actions relabelled.
  augment: none
  # A policy checkpoint whose weights start the run (null: random init, as in
  # the paper).  Its architecture must be the variant's: a GAT-G checkpoint can
  # start GAT-GS, which differs only in whom agents hear.
  init_from: null
  epochs: 500
  # Online expert (4.6): every C epochs, n random training cases are rolled out
  # with the current policy under collision shielding.  Failed cases are
  # continued by ECBS from the stuck state and added; successful cases whose
  # flowtime variation exceeds r_d re-add their expert trajectory.
  online_expert:
    every_epochs: 5
    cases: 200
    # r_d: the paper gives no number; 0.1 is ours (the GAT-GS target f_v is
    # 0.065, so a case 10% slower than the expert is "deviating").
    deviation_ratio: 0.1
    # The stuck state: the first step from which no agent moves for this many
    # steps; if the team never stands still that long, the state at the time
    # limit.
    stuck_steps: 3
    # ECBS limits of the continuation solves.
    expert_time_limit_s: 10.0
    # The shield of these rollouts: idle (the paper's) or pibt (CS-PIBT with
    # config/sim.yaml's preferences), so the states collected are the ones a
    # fleet under that shield reaches.
    shield: idle
  # Validation success (and flowtime variation) with the real simulator
  # (gatgs_ros.policy.simulator, exact engine) at every online-expert check,
  # on `cases` solved validation cases spread evenly over all of them, so over
  # every validation map (runs made before that change take the first `cases`;
  # run.json's validation_pick says which, a run keeps its own); the best
  # checkpoint is the one with the highest success (ties: lower f_v).  The
  # rollouts of training and validation run without strategy switching (4.7 is
  # for deployment), so they measure the learned policy itself.
  validation:
    cases: 100
    strategy_switch: false
    # idle or pibt, as for the online expert.
    shield: idle
  # Stop (after a finished epoch, state saved) once this many minutes of wall
  # time have passed in this run; null: no limit.  Rerunning resumes.
  time_budget_min: null
  progress: true
  # Names of the files under the run folder.
  files:
    state: state.pt
    last: last.pt
    best: best.pt
    log_csv: log.csv
    log_png: log.png
    additions: additions.npz
  presets:
    # A working (not good) model in well under 2 minutes on the quick dataset:
    # the tests use it.  A larger lr so a couple of epochs visibly learn.
    quick:
      lr: 1.0e-3
      epochs: 2
      batch_team_steps: 16
      lr_milestones: [100]
      online_expert: {every_epochs: 2, cases: 4}
      validation: {cases: 4}
    # What the shipped models were trained with on this 2-core machine: the
    # paper's settings, fewer epochs (the run is resumable toward `paper`).
    default:
      epochs: 60
      lr_milestones: [200, 400]
    # The paper's settings with a 10x learning rate (1e-3, halved at epochs
    # 40 and 70): the default run plateaued at lr 1e-4 well before its end,
    # and this 2-core machine affords ~100 epochs in two hours, not 600.
    fast:
      lr: 1.0e-3
      epochs: 100
      lr_milestones: [40, 70]
    # Fine-tuning from --init-from: the fast preset's last learning rate
    # (2.5e-4), halved once.
    warm_start:
      lr: 2.5e-4
      epochs: 40
      lr_milestones: [20]
    # Section 5.1.
    paper:
      epochs: 600
      lr_milestones: [200, 400]
