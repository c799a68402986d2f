"""``gatgs train``: imitation learning of one policy variant, resumable.

``gatgs train --variant gat_gs --data data/default --preset default --out runs/gat_gs``
trains (paper 4.6: cross-entropy, Adam, halving learning rate, online expert
every C epochs) and writes ``best.pt`` / ``last.pt`` checkpoints, a CSV log and
a PNG plot into ``--out``.  The same command with ``--resume`` continues an
interrupted or time-limited run exactly where it stopped.
"""

from __future__ import annotations

from gatgs_ros.cli.main import EXIT_OK, UsageError, finite_float, output_folder
from gatgs_ros.config import load_config
from gatgs_ros.core.arbiter import SHIELDS


def register(subparsers):
    """Add the ``train`` subcommand."""
    cfg = load_config("training")["train"]
    parser = subparsers.add_parser(
        "train", help="train a policy variant by imitation of the expert",
        description="Train a variant (gat_gs, gat_s, gat_g, gnn, magat_b) on a dataset "
        "made by `gatgs dataset`.")
    parser.add_argument("--variant", default="gat_gs", help="variant (default %(default)s)")
    parser.add_argument("--data", required=True, help="dataset folder")
    parser.add_argument("--out", required=True, help="run folder (e.g. runs/gat_gs)")
    parser.add_argument("--preset", choices=sorted(cfg["presets"]), default="default",
                        help="training preset (default %(default)s)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out from its last saved epoch")
    parser.add_argument("--epochs", type=int, default=None,
                        help="total epochs (default: the preset's)")
    parser.add_argument("--threads", type=int, default=None,
                        help=f"torch threads (default {cfg['threads']})")
    parser.add_argument("--workers", type=int, default=None,
                        help="processes that build the samples when the run starts "
                        "(default: one per core)")
    parser.add_argument("--device", default=None,
                        help="cpu (default) or cuda[:N]: where the net trains")
    parser.add_argument("--time-budget-min", type=finite_float, default=None,
                        help="stop after the epoch that passes this many minutes")
    parser.add_argument("--lr", type=finite_float, default=None,
                        help="initial learning rate (default: the preset's)")
    parser.add_argument("--skip-loss-weight", type=finite_float, default=None,
                        help="weight of the auxiliary loss on the aggregation-skipped "
                        "MLP (default: the preset's; 0 = the paper's loss)")
    parser.add_argument("--selection-loss-weight", type=finite_float, default=None,
                        help="weight of the loss that teaches GAT-GS/GAT-S's temporary "
                        "actions whom to ask (needs --request-sets candidates; default: "
                        "the preset's, 0)")
    parser.add_argument("--request-sets", choices=["selection", "candidates"], default=None,
                        help="whom GAT-GS/GAT-S agents hear in training: S_i as at "
                        "inference, or every quadrant candidate (default: the preset's)")
    parser.add_argument("--batch-agents", choices=["needed", "all"], default=None,
                        help="agents of a team step in a minibatch: those the loss needs "
                        "(default), or all (runs made before this option)")
    parser.add_argument("--augment", choices=["none", "symmetries"], default=None,
                        help="train on the grid's 8 symmetries of each team step "
                        "(default none, as the paper)")
    parser.add_argument("--init-from", default=None, metavar="CHECKPOINT",
                        help="start from this checkpoint's weights (same architecture; "
                        "e.g. models/gat_g.pt for gat_gs) instead of a random init")
    parser.add_argument("--rollout-shield", choices=list(SHIELDS), default=None,
                        help="shield of the online-expert and validation rollouts: idle "
                        "(the paper's, default) or pibt (CS-PIBT)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.set_defaults(func=run)


def run(args) -> int:
    """Train, print where the checkpoints are."""
    from gatgs_ros.training import dataset as ds  # noqa: PLC0415
    from gatgs_ros.settings import sim_settings, train_config  # noqa: PLC0415
    from gatgs_ros.training.train import TrainingError, train  # noqa: PLC0415

    for flag, value in (("--epochs", args.epochs), ("--threads", args.threads),
                        ("--workers", args.workers),
                        ("--time-budget-min", args.time_budget_min), ("--lr", args.lr)):
        if value is not None and value <= 0:
            raise UsageError(f"{flag} must be positive, got {value}")
    for flag, value in (("--skip-loss-weight", args.skip_loss_weight),
                        ("--selection-loss-weight", args.selection_loss_weight)):
        if value is not None and value < 0:
            raise UsageError(f"{flag} must be >= 0, got {value}")
    output_folder("--out", args.out)
    overrides = {"epochs": args.epochs, "threads": args.threads, "lr": args.lr,
                 "skip_loss_weight": args.skip_loss_weight,
                 "selection_loss_weight": args.selection_loss_weight,
                 "request_sets": args.request_sets,
                 "batch_agents": args.batch_agents, "device": args.device,
                 "workers": args.workers,
                 "augment": args.augment,
                 "time_budget_min": args.time_budget_min, "init_from": args.init_from,
                 "progress": False if args.no_progress else None}
    if args.rollout_shield:
        overrides.update(online_expert={"shield": args.rollout_shield},
                         validation={"shield": args.rollout_shield})
    try:
        cfg = train_config(args.preset, overrides)
    except KeyError as err:
        raise UsageError(str(err).strip('"')) from None
    try:
        result = train(args.variant, args.data, args.out, cfg, sim_settings(),
                       resume=args.resume, log=lambda msg: print(msg, flush=True))
    except (TrainingError, ds.DatasetError) as err:
        raise UsageError(str(err)) from None
    best = result["best"] or {}
    print(f"{result['status']} at epoch {result['epoch']}: best validation success "
          f"{best.get('success')} (epoch {best.get('epoch')}), "
          f"{result['team_steps']} team steps; checkpoints in {result['out']}")
    return EXIT_OK
