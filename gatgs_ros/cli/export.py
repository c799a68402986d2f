"""``gatgs export``: write the torch-free export (``.npz``) of policy checkpoints.

A robot's ``agent`` loads the export without torch and decides the same bits
(:mod:`gatgs_ros.policy.export`); rerun this after training a checkpoint anew.
"""

from __future__ import annotations

from pathlib import Path

from gatgs_ros.cli.main import EXIT_OK, UsageError


def register(subparsers):
    """Add the ``export`` subcommand."""
    parser = subparsers.add_parser(
        "export", help="write the torch-free .npz export of checkpoints (for the agent)",
        description="Write each checkpoint's export beside it (MODEL.npz), or to --out.")
    parser.add_argument("checkpoints", nargs="+", metavar="MODEL.pt",
                        help="policy checkpoints (e.g. models/gat_gs.pt)")
    parser.add_argument("--out", help="the export file (one checkpoint only)")
    parser.set_defaults(func=run)


def run(args) -> int:
    """Export every checkpoint; print what was written."""
    from gatgs_ros.policy.checkpoint import CheckpointError, checkpoint_label  # noqa: PLC0415
    from gatgs_ros.policy.export import SUFFIX, export_checkpoint  # noqa: PLC0415

    if args.out and len(args.checkpoints) > 1:
        raise UsageError("--out names one file: give one checkpoint with it")
    if args.out and not args.out.endswith(SUFFIX):
        raise UsageError(f"--out: an export is a {SUFFIX} file, got {args.out}")
    for checkpoint in args.checkpoints:
        if not Path(checkpoint).is_file():
            raise UsageError(f"checkpoint not found: {checkpoint}")
    for checkpoint in args.checkpoints:
        try:
            out = export_checkpoint(checkpoint, args.out)
        except (CheckpointError, OSError) as err:
            raise UsageError(str(err)) from None
        print(f"exported {checkpoint} ({checkpoint_label(checkpoint)}) -> {out} "
              f"({out.stat().st_size // 1024} KiB)")
    return EXIT_OK
