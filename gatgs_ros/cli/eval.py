"""``gatgs eval``: roll policy variants out on a folder of MovingAI cases and score them.

Reads the ``.map``/``.scen`` pairs that ``gatgs cases`` writes (its
``index.json`` when present, else every ``*.scen`` beside a ``.map`` of the same
stem), solves each case once with the ECBS expert (time limit 3 x its
makespan, paper section 5.3; the reference for ``f_v``), runs every variant
through the in-process simulator, and prints per variant: success rate, mean
flowtime variation (successful cases), mean makespan (successful cases) and
communication frequency (mean feature transfers per episode).  Cases the expert
cannot solve are still run (with the fallback limit) and written out, but left
out of every variant's aggregates alike.  ``--horizon N`` runs every episode at
most ``N`` steps instead (as MAPF benchmarks do); ``--no-expert`` skips the
expert (no ``f_v``; every case is scored).  Every row also reports the sum of
costs over its lower bound, the sum of start-goal distances (``SoC/LB``).
A start on another robot's goal, legal in MovingAI scenarios, is accepted.

Lifelong (``--lifelong --horizon N``): a robot that reaches its goal takes its
next one, from a seeded task stream (``--task-seed S``, default 0) or a task file
(``--tasks FILE``, :mod:`gatgs_ros.core.tasks`); every variant runs the same
goals, and the table gives throughput (goals reached per step, its interval),
goals and transfers per episode, and each variant's throughput over ``pibt``'s.
``--out`` writes one JSON line per case and variant: case, variant, success,
makespan, flowtime, comm count, paths, modes, transfers, and the expert
reference.

Paired comparison (the ablation of section 5.4): ``--paired-against VARIANT``
prints, for every other variant, its success against that one's on the same
cases (difference with Newcombe's paired interval, exact McNemar p) and the
mean paired ``f_v`` difference on the cases both solve, with a verdict on
"VARIANT is better" (see :mod:`gatgs_ros.evaluation.paired`).
``--summary-out`` writes the table (with Wilson intervals) and those
comparisons as one JSON object.

Shield: ``--shield idle|pibt`` (default ``config/sim.yaml``'s ``pibt``, CS-PIBT;
``idle`` is the paper's), ``--preferences sorted|sampled`` and ``--temperature T``
for how the learned logits become PIBT's preference orders, ``--swap on|off``
for PIBT's swap, ``--hindrance on|off`` for its hindrance re-ranking.  The variant ``pibt``
is the non-learned baseline (PIBT with distance-to-goal preferences, no model).

Models: ``--model PATH`` (a checkpoint used for every variant, or a folder
holding ``<weights>.pt`` per variant), ``--model VARIANT=PATH`` (repeatable),
the shipped ``models/`` folder by default, or ``--untrained --seed S`` for
smoke tests.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Dict, List, Tuple

from gatgs_ros.cli.main import EXIT_OK, UsageError, finite_float
from gatgs_ros.config import load_config
from gatgs_ros.core.arbiter import ARBITRATIONS, BASELINE, PIBT, SHIELDS
from gatgs_ros.core.preferences import PREFERENCE_KINDS
from gatgs_ros.settings import sim_settings


def register(subparsers):
    """Add the ``eval`` subcommand."""
    defaults = load_config("policy")["eval"]
    parser = subparsers.add_parser(
        "eval", help="evaluate policy variants on a folder of .map/.scen cases",
        description="Roll policy variants out on MovingAI cases and report success rate, "
                    "flowtime variation, makespan and communication frequency.")
    parser.add_argument("--cases", required=True, help="folder of .map/.scen pairs")
    parser.add_argument("--variants", default=",".join(defaults["variants"]),
                        help="comma-separated variants (default %(default)s)")
    parser.add_argument("--model", action="append", default=[],
                        help="checkpoint file or folder, or VARIANT=PATH (repeatable)")
    parser.add_argument("--untrained", action="store_true",
                        help="use untrained weights (smoke tests only)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the untrained weights (default %(default)s)")
    parser.add_argument("--gain", type=finite_float, default=1.0,
                        help="scale of the untrained weights (default %(default)s; ~8 makes "
                             "a random policy react to its neighbours)")
    parser.add_argument("--shield", choices=SHIELDS, default=None,
                        help="idle (the paper's) or pibt (CS-PIBT); default config/sim.yaml's")
    parser.add_argument("--preferences", choices=PREFERENCE_KINDS, default=None,
                        help="pibt: sorted or sampled preference orders (default sim.yaml's)")
    parser.add_argument("--temperature", type=finite_float, default=None,
                        help="pibt: softmax temperature of sampled orders (default sim.yaml's)")
    parser.add_argument("--distance-weight", type=finite_float, default=None,
                        help="pibt: weight of the goal-distance prior on the logits "
                        "(default sim.yaml's)")
    parser.add_argument("--swap", choices=("on", "off"), default=None,
                        help="pibt: PIBT's swap in corridors (default sim.yaml's)")
    parser.add_argument("--hindrance", choices=("on", "off"), default=None,
                        help="pibt: of equally good moves take the one fewer neighbours "
                             "need (default sim.yaml's)")
    parser.add_argument("--arbitration", choices=ARBITRATIONS, default=None,
                        help="pibt: one arbiter plans everyone, or the robots negotiate "
                             "(the same moves; default sim.yaml's)")
    parser.add_argument("--out", default=None, help="write per-case JSON lines here")
    parser.add_argument("--paired-against", default=None, metavar="VARIANT",
                        help="compare every other variant with VARIANT on the same cases "
                        "(success difference with Newcombe's interval, exact McNemar p, "
                        "paired f_v difference)")
    parser.add_argument("--summary-out", default=None, metavar="PATH",
                        help="write the table and the paired comparisons as one JSON object")
    parser.add_argument("--horizon", type=int, default=None, metavar="N",
                        help="every episode runs at most N steps (default: time_limit_factor "
                        "x the expert's makespan, config/sim.yaml)")
    parser.add_argument("--no-expert", action="store_true",
                        help="solve no case with the expert: no f_v, every case scored "
                        "(the limit is --horizon, else sim.yaml's fallback rule)")
    parser.add_argument("--lifelong", action="store_true",
                        help="lifelong episodes of --horizon steps: a robot that reaches its "
                        "goal takes its next one; scored by throughput (goals per step)")
    parser.add_argument("--tasks", default=None, metavar="FILE",
                        help="with --lifelong: the goals of every robot from this task file "
                        "(JSON {\"goals\": [[[row, col], ...], ...]}) instead of a stream")
    parser.add_argument("--task-seed", type=int, default=None, metavar="S",
                        help="with --lifelong: the seed of the task stream (default 0)")
    parser.add_argument("--limit", type=int, default=None, help="evaluate the first N cases")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def find_cases(folder: Path) -> List[Tuple[Path, Path]]:
    """Return the ``(map, scen)`` pairs of a cases folder, in index (or name) order."""
    index = folder / load_config("cases")["cli"]["index_file"]
    if index.is_file():
        try:
            entries = json.loads(index.read_text())["cases"]
            return [(folder / e["map"], folder / e["scen"]) for e in entries]
        except (ValueError, KeyError, TypeError) as err:
            raise UsageError(f"{index}: malformed case index ({err})") from None
    pairs = []
    for scen in sorted(folder.glob("*.scen")):
        mp = scen.with_suffix(".map")
        if mp.is_file():
            pairs.append((mp, scen))
    return pairs


def _variants(text: str) -> List[str]:
    from gatgs_ros.settings import variant_names  # noqa: PLC0415 (torch-free, but lazy)

    names = [v.strip() for v in text.split(",") if v.strip()]
    known = variant_names() + [BASELINE]
    bad = [v for v in names if v not in known]
    if bad or not names:
        raise UsageError(f"unknown variant(s) {', '.join(bad) or '(none)'}; "
                         f"known: {', '.join(known)}")
    return names


def _model_paths(args, variants: List[str]) -> Dict[str, Path]:
    from gatgs_ros.policy.checkpoint import ModelNotFound, resolve_model_file  # noqa: PLC0415

    general, specific = [], {}
    for item in args.model:
        name, sep, path = item.partition("=")
        if sep and name in variants:
            specific[name] = Path(path)
        elif sep and not Path(item).exists():
            raise UsageError(f"--model {item}: {name!r} is not one of the variants evaluated")
        else:
            general.append(Path(item))
    if len(general) > 1:
        raise UsageError("give one --model PATH, or VARIANT=PATH per variant")
    out = {}
    for v in variants:
        if v == BASELINE:
            continue
        try:
            out[v] = resolve_model_file(v, specific.get(v, general[0] if general else None))
        except ModelNotFound as err:
            raise UsageError(f"--model: {err}: pass --model PATH, or --untrained --seed S "
                             "for a smoke test") from None
    return out


def _policies(args, variants):
    from gatgs_ros.policy.api import Policy  # noqa: PLC0415 (torch is slow to import)
    from gatgs_ros.policy.checkpoint import CheckpointError  # noqa: PLC0415

    if args.untrained:
        if args.model:
            raise UsageError("--untrained and --model exclude each other")
        return {v: None if v == BASELINE else Policy.untrained(v, args.seed, args.gain)
                for v in variants}
    paths = _model_paths(args, variants)
    out = {BASELINE: None} if BASELINE in variants else {}
    for v in variants:
        if v == BASELINE:
            continue
        try:
            out[v] = Policy.load(paths[v], v)
        except CheckpointError as err:
            raise UsageError(str(err)) from None
    return out


def run(args) -> int:
    """Evaluate, print the table, write the JSON lines."""
    folder = Path(args.cases)
    if not folder.is_dir():
        raise UsageError(f"--cases: not a folder: {folder}")
    if args.limit is not None and args.limit <= 0:
        raise UsageError(f"--limit must be positive, got {args.limit}")
    if args.horizon is not None and args.horizon <= 0:
        raise UsageError(f"--horizon must be positive, got {args.horizon}")
    if args.lifelong and args.horizon is None:
        raise UsageError("--lifelong needs --horizon N (a lifelong episode has no end)")
    if not args.lifelong and (args.tasks is not None or args.task_seed is not None):
        raise UsageError(f"{'--tasks' if args.tasks is not None else '--task-seed'} needs "
                         "--lifelong")
    if args.tasks is not None and args.task_seed is not None:
        raise UsageError("--tasks and --task-seed exclude each other (a file or a stream)")
    if args.lifelong and args.paired_against is not None:
        raise UsageError("--paired-against compares success: not for --lifelong")
    if args.tasks is not None and not Path(args.tasks).is_file():
        raise UsageError(f"--tasks: no such file: {args.tasks}")
    pairs = find_cases(folder)
    if not pairs:
        raise UsageError(f"--cases: no .map/.scen pairs in {folder}")
    pairs = pairs[:args.limit] if args.limit else pairs
    variants = _variants(args.variants)
    if args.paired_against is not None and args.paired_against not in variants:
        raise UsageError(f"--paired-against {args.paired_against}: not one of the variants "
                         f"evaluated ({', '.join(variants)})")
    if args.paired_against is not None and len(variants) < 2:
        raise UsageError("--paired-against needs at least one other variant")
    overrides = {"shield": args.shield, "preferences": args.preferences,
                 "temperature": args.temperature, "distance_weight": args.distance_weight,
                 "swap": None if args.swap is None else args.swap == "on",
                 "hindrance": None if args.hindrance is None else args.hindrance == "on",
                 "arbitration": args.arbitration}
    try:
        sim = sim_settings().with_shielding(overrides)
    except ValueError as err:
        raise UsageError(str(err)) from None
    settings = sim.shielding

    import torch  # noqa: PLC0415
    from tqdm import tqdm  # noqa: PLC0415

    from gatgs_ros.core.cases import InvalidCaseError  # noqa: PLC0415
    from gatgs_ros.core.movingai import load_case  # noqa: PLC0415
    from gatgs_ros.evaluation.aggregation import summarize  # noqa: PLC0415
    from gatgs_ros.evaluation.paired import compare_all  # noqa: PLC0415
    from gatgs_ros.core.tasks import TaskError, read_task_file, task_stream  # noqa: PLC0415
    from gatgs_ros.evaluation.rollouts import evaluate  # noqa: PLC0415

    if sim.torch_threads:
        torch.set_num_threads(sim.torch_threads)
    policies = _policies(args, variants)
    out = None
    if args.summary_out:
        _writable(args.summary_out, "--summary-out")
    if args.out:
        try:
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            out = open(args.out, "w")
        except OSError as err:
            raise UsageError(f"--out: cannot write {args.out}: {err.strerror}") from None
    records: Dict[str, List[dict]] = {v: [] for v in variants}
    unsolved = set()
    bar = tqdm(total=len(pairs) * len(variants), unit="run", file=sys.stderr,
               disable=args.no_progress or not load_config("policy")["eval"]["progress"])

    def cases():
        for mp, scen in pairs:
            try:
                case = load_case(mp, scen, allow_overlap=True)
            except (InvalidCaseError, ValueError, OSError) as err:
                raise UsageError(f"{scen}: {err}") from None
            bar.set_postfix_str(case.name)
            yield case

    def tasks_for(case):
        try:
            if args.tasks:
                return read_task_file(args.tasks, case.gmap, case.starts)
            return task_stream(case.gmap, case.starts, case.goals, args.task_seed or 0)
        except TaskError as err:
            raise UsageError(f"--tasks: {err} (case {case.name})") from None

    try:
        for case, rollout, expert in evaluate(
                cases(), {v: policies[v] for v in variants}, sim, args.horizon,
                not args.no_expert, tasks_for if args.lifelong else None):
            rec = rollout.result.to_dict()
            if expert is not None:
                rec["expert_reason"] = expert.reason
                if expert.makespan is None and not args.no_expert:
                    unsolved.add(case.name)
            records[rollout.method].append(rec)
            if out:
                out.write(json.dumps(rec, separators=(",", ":")) + "\n")
            bar.update(1)
    finally:
        bar.close()
        if out:
            out.close()
    unsolved = len(unsolved)
    print(f"{len(pairs)} cases from {folder}"
          + (f"; {unsolved} left out (the expert found no solution)" if unsolved else ""))
    rule = settings.rule
    print(f"shield {settings.shield}"
          + (f" ({rule.kind} preferences, temperature {rule.temperature:g}, "
             f"distance weight {rule.distance_weight:g}, swap {'on' if settings.swap else 'off'}, "
             f"hindrance {'on' if settings.hindrance else 'off'}, "
             f"{settings.arbitration} arbitration)"
             if settings.shield == PIBT else "")
          + (f"; the {BASELINE} baseline always runs under pibt"
             if BASELINE in variants and settings.shield != PIBT else ""))
    width = max(12, *(len(v) for v in variants))
    config = load_config("bench")
    confidence = float(config["confidence"])
    if args.lifelong:
        return _report_lifelong(args, folder, len(pairs), settings, records, width,
                                confidence)
    print(("no expert: " if args.no_expert else "")
          + (f"horizon {args.horizon} steps" if args.horizon
             else "limit: time_limit_factor x the expert's makespan"))
    print(f"{'variant':<{width}} {'cases':>5} {'success':>8} {'f_v':>8} {'makespan':>9} "
          f"{'SoC/LB':>7} {'comm/ep':>9} {'wall s':>7}")

    # the aggregates of gatgs bench, over the cases the expert solved (all without one)
    def scored_case(record):
        return args.no_expert or record["expert_makespan"] is not None

    scored = {v: [r for r in records[v] if scored_case(r)] for v in variants}
    summaries = {v: summarize("", v, scored[v], confidence) for v in variants}
    for v, s in summaries.items():
        print(f"{v:<{width}} {s.cases:>5} {s.success_rate:>8.3f} {s.fv_mean:>8.4f} "
              f"{s.makespan_mean:>9.1f} {s.soc_ratio_mean:>7.3f} {s.cf_mean:>9.1f} "
              f"{s.wall_mean_s:>7.2f}")
    paired = []
    if args.paired_against is not None:
        # paired by position (case i of every variant is the same case), whatever the names
        numbered = {v: [dict(r, position=i) for i, r in enumerate(records[v])
                        if scored_case(r)] for v in variants}
        paired = compare_all(numbered, args.paired_against, confidence, key="position")
        print(f"paired against {args.paired_against} on the same cases "
              f"({round(100 * confidence)}% intervals; verdict on '{args.paired_against} "
              "solves more'):")
        for comparison in paired:
            print("  " + comparison.line(config["labels"]))
    if args.out:
        print(f"wrote {sum(len(r) for r in records.values())} records to {args.out}")
    if args.summary_out:
        _write_summary(args, folder, len(pairs), unsolved, settings, confidence, summaries,
                       paired)
        print(f"wrote the summary to {args.summary_out}")
    return EXIT_OK


def _report_lifelong(args, folder, cases, settings, records, width, confidence) -> int:
    """Print (and write) the throughput table of a lifelong evaluation."""
    from gatgs_ros.evaluation.aggregation import summarize_lifelong  # noqa: PLC0415

    source = f"task file {args.tasks}" if args.tasks else f"task stream seed {args.task_seed or 0}"
    print(f"lifelong: horizon {args.horizon} steps, {source}")
    pct = round(100 * confidence)
    print(f"{'variant':<{width}} {'cases':>5} {'goals/step':>10} {f'{pct}% CI':>15} "
          f"{'goals/ep':>9} {'comm/ep':>9} {'wall s':>7}")
    summaries = {v: summarize_lifelong(v, r, confidence) for v, r in records.items()}
    for v, s in summaries.items():
        print(f"{v:<{width}} {s.cases:>5} {s.throughput_mean:>10.3f} "
              f"{f'[{s.ci_low:.3f}, {s.ci_high:.3f}]':>15} {s.goals_mean:>9.1f} "
              f"{s.cf_mean:>9.1f} {s.wall_mean_s:>7.2f}")
    if BASELINE in summaries:
        base = summaries[BASELINE].throughput_mean
        for v, s in summaries.items():
            if v != BASELINE and base > 0:
                print(f"{v}: {s.throughput_mean / base:.3f} x {BASELINE}'s throughput")
    if args.out:
        print(f"wrote {sum(len(r) for r in records.values())} records to {args.out}")
    if args.summary_out:
        doc = {"cases_folder": str(folder), "cases": cases, "lifelong": True,
               "horizon": args.horizon, "tasks": args.tasks,
               "task_seed": None if args.tasks else (args.task_seed or 0),
               "shield": settings.as_dict(), "confidence": confidence,
               "models": "untrained" if args.untrained else (args.model or "shipped"),
               "variants": [s.as_dict() for s in summaries.values()]}
        Path(args.summary_out).write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote the summary to {args.summary_out}")
    return EXIT_OK


def _writable(path: str, flag: str) -> None:
    """Refuse, before any episode runs, a path that cannot be written."""
    try:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        with open(path, "a"):
            pass
    except OSError as err:
        raise UsageError(f"{flag}: cannot write {path}: {err.strerror}") from None


def _write_summary(args, folder, cases, unsolved, settings, confidence, summaries, paired):
    """Write ``--summary-out``: the run's settings, the table, the paired comparisons."""
    def clean(value):
        # JSON has no NaN: undefined means (no success) become null
        if isinstance(value, float) and not math.isfinite(value):
            return None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        return value

    doc = {"cases_folder": str(folder), "cases": cases, "expert_unsolved": unsolved,
           "expert": not args.no_expert, "horizon": args.horizon,
           "shield": settings.as_dict(), "confidence": confidence,
           "models": "untrained" if args.untrained else (args.model or "shipped"),
           "variants": [dict(s.as_dict(), variant=v) for v, s in summaries.items()],
           "paired_against": args.paired_against,
           "paired": [p.as_dict() for p in paired]}
    Path(args.summary_out).write_text(json.dumps(clean(doc), indent=1) + "\n")
