"""``gatgs bench``: reproduce section 5 of the paper (Table 2, Fig. 7) into one results folder.

Defaults come from ``config/bench.yaml``; see ``docs/evaluation.md`` for the
outputs.  A rerun into the same folder resumes: finished cases are skipped.
"""

from __future__ import annotations

from gatgs_ros.cli.main import EXIT_OK, UsageError, output_folder


def register(subparsers):
    """Add the ``bench`` subcommand."""
    from gatgs_ros.config import load_config  # noqa: PLC0415

    cfg = load_config("bench")
    parser = subparsers.add_parser(
        "bench", help="run every method on every preset: success, f_v, c_f, Fig. 7, Table 2",
        description="Benchmark the learned methods against the ECBS expert on seeded cases "
        "of the Table 1 presets; resumable (a rerun skips finished cases).")
    parser.add_argument("--presets", nargs="+", metavar="PRESET",
                        help="presets or category_1 / category_2 (default: "
                        f"{' '.join(cfg['presets'])})")
    parser.add_argument("--methods", nargs="+", metavar="METHOD",
                        help=f"learned methods (default: {' '.join(cfg['methods'])}); "
                        "the expert row is always added")
    parser.add_argument("--shields", nargs="+", metavar="SHIELD",
                        help="shields every method runs under: idle (the paper's), "
                        "noswap (plain PIBT), nohindrance (CS-PIBT without "
                        "hindrance) and/or "
                        f"pibt (CS-PIBT, adds the PIBT baseline row; default: "
                        f"{' '.join(cfg['shields'])})")
    parser.add_argument("--dense", action="store_true",
                        help="the dense-fleet section of config/bench.yaml: presets "
                        f"{' '.join(cfg['dense']['presets'])}, horizon "
                        f"{cfg['dense']['horizon']}, no expert (the other flags override it)")
    parser.add_argument("--lifelong", action="store_true",
                        help="the lifelong section of config/bench.yaml: presets "
                        f"{' '.join(cfg['lifelong']['presets'])}, horizon "
                        f"{cfg['lifelong']['horizon']}, task stream seed "
                        f"{cfg['lifelong']['task_seed']}: throughput against fleet size")
    parser.add_argument("--task-seed", type=int, metavar="S",
                        help="the task stream's seed of a --lifelong run")
    parser.add_argument("--cases", type=int, help=f"cases per preset (default {cfg['cases']})")
    parser.add_argument("--seed", type=int, help=f"case seed (default {cfg['seed']})")
    parser.add_argument("--time-limit-factor", type=float,
                        help="episode limit = factor x expert makespan "
                        f"(default {cfg['time_limit_factor']})")
    parser.add_argument("--horizon", type=int, metavar="N",
                        help="every episode runs at most N steps (default: the factor's "
                        "rule)")
    parser.add_argument("--no-expert", action="store_true",
                        help="solve no case with the expert: no f_v, every case scored")
    parser.add_argument("--out", required=True, help="results folder (created; reused to resume)")
    parser.add_argument("--workers", type=int,
                        help="parallel processes (default: every core)")
    parser.add_argument("--models", help="folder of the <weights>.pt checkpoints "
                        "(default: the shipped models/)")
    parser.add_argument("--untrained", action="store_true",
                        help="seeded random weights instead of checkpoints (smoke runs only)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.set_defaults(func=run)


def run(args) -> int:
    """Run or resume the bench and print where the outputs are."""
    from gatgs_ros.config import load_config  # noqa: PLC0415
    from gatgs_ros.evaluation.bench import BenchError, BenchSpec, run_bench  # noqa: PLC0415
    from gatgs_ros.settings import sim_settings  # noqa: PLC0415

    if args.untrained and args.models:
        raise UsageError("--untrained and --models exclude each other")
    if args.dense and args.lifelong:
        raise UsageError("--dense and --lifelong exclude each other")
    if args.task_seed is not None and not args.lifelong:
        raise UsageError("--task-seed needs --lifelong")
    output_folder("--out", args.out)
    try:
        spec = BenchSpec.from_config(
            args.out, load_config("bench"), sim_settings(),
            section="dense" if args.dense else "lifelong" if args.lifelong else None,
            horizon=args.horizon, task_seed=args.task_seed,
            solve_expert=False if args.no_expert else None, presets=args.presets,
            methods=args.methods, shields=args.shields, cases=args.cases, seed=args.seed,
            workers=args.workers, time_limit_factor=args.time_limit_factor,
            untrained=args.untrained or None, models_dir=args.models,
            progress=False if args.no_progress else None)
        result = run_bench(spec)
    except BenchError as err:
        raise UsageError(str(err)) from None
    excluded = sum(len(v) for v in result.excluded.values())
    print(f"gatgs bench: {result.ran} episodes run, {result.skipped} already done, "
          f"{excluded} case(s) left out (expert unsolved), {result.wall_s:.1f} s")
    for path in result.files:
        print(f"  {path}")
    return EXIT_OK
