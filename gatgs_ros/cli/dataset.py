"""``gatgs dataset``: random maps and cases solved by the ECBS expert, for training.

Writes one compressed numpy shard per map (see :mod:`gatgs_ros.training.dataset`),
split 70/15/15 by map, in parallel, resumable: rerunning the same command
finishes an interrupted run without solving any finished map again.  Cases the
expert cannot solve are counted and reported.
"""

from __future__ import annotations

import json

from gatgs_ros.cli.main import EXIT_OK, UsageError, non_negative_int, output_folder
from gatgs_ros.config import load_config

PRESETS = ("quick", "default", "paper")


def register(subparsers):
    """Add the ``dataset`` subcommand."""
    cfg = load_config("training")["dataset"]
    parser = subparsers.add_parser(
        "dataset", help="generate an expert (ECBS) dataset for imitation learning",
        description="Generate maps and cases (paper 5.1), solve them with ECBS, "
        "store the expert trajectories.  Rerun the same command to resume.")
    parser.add_argument("--out", required=True, help="dataset folder (e.g. data/default)")
    parser.add_argument("--preset", choices=sorted(cfg["presets"]), default="default",
                        help="dataset size (default %(default)s; paper: 500 maps x 60)")
    parser.add_argument("--maps", type=int, default=None, help="override the map count")
    parser.add_argument("--cases-per-map", type=int, default=None,
                        help="override the cases per map")
    parser.add_argument("--case-preset", default=None,
                        help=f"map size and team (default {cfg['case_preset']})")
    parser.add_argument("--seed", type=non_negative_int, default=None,
                        help=f"random seed (default {cfg['seed']})")
    parser.add_argument("--workers", type=int, default=None,
                        help="worker processes (default: every CPU core)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args) -> int:
    """Generate or finish the dataset and print its summary."""
    from gatgs_ros.presets import get_preset  # noqa: PLC0415
    from gatgs_ros.settings import dataset_config, expert_settings  # noqa: PLC0415
    from gatgs_ros.training import dataset as ds  # noqa: PLC0415

    for flag, value in (("--maps", args.maps), ("--cases-per-map", args.cases_per_map),
                        ("--workers", args.workers)):
        if value is not None and value <= 0:
            raise UsageError(f"{flag} must be positive, got {value}")
    output_folder("--out", args.out)
    if args.case_preset is not None:
        try:
            get_preset(args.case_preset)
        except KeyError as err:
            raise UsageError(str(err).strip('"')) from None
    cfg = dataset_config(args.preset, {"maps": args.maps, "seed": args.seed,
                                       "cases_per_map": args.cases_per_map,
                                       "case_preset": args.case_preset})
    try:
        summary = ds.generate(args.out, cfg, expert_settings().ecbs, workers=args.workers,
                              progress=False if args.no_progress else None)
    except ds.DatasetError as err:
        raise UsageError(str(err)) from None
    for split in ds.SPLITS:
        s = summary[split]
        unsolved = sum(s["unsolved"].values())
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(s["unsolved"].items()))
        print(f"{split}: {s['maps']} maps, {s['cases']} cases, {s['solved']} solved, "
              f"{unsolved} unsolved{' (' + reasons + ')' if reasons else ''}, "
              f"{s['team_steps']} expert team steps")
    print(f"{summary['solved_this_run']} maps solved in this run, "
          f"{summary['skipped_existing_maps']} already done; summary in "
          f"{args.out}/{ds.SUMMARY_FILE}")
    if args.no_progress:
        print(json.dumps({k: summary[k] for k in ds.SPLITS}, sort_keys=True))
    return EXIT_OK
