"""Benchmark of the ECBS expert on the Table 1 presets (speed is measured here, not in tests).

For each preset: solve ``--cases`` seeded cases with ECBS, print the success
rate within the time limit and the median and 95th-percentile solve time; on
the small presets also solve with plain CBS and print ECBS's sum-of-costs
ratio to the optimum.  Output is a Markdown table, ready for the README.

    PYTHONPATH=. python bench/expert.py --presets 20x20_10 50x50_60 --cases 20
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gatgs_ros.core.astar import DistanceCache  # noqa: E402
from gatgs_ros.presets import CATEGORY_1, CATEGORY_2, PRESETS, generate_cases  # noqa: E402
from gatgs_ros.core.cbs import solve_cbs  # noqa: E402
from gatgs_ros.config import load_config  # noqa: E402
from gatgs_ros.core.ecbs import solve_ecbs  # noqa: E402
from gatgs_ros.core.metrics import percentile  # noqa: E402
from gatgs_ros.settings import expert_settings  # noqa: E402

PERCENTILE = 0.95


def bench_preset(name, cases, seed, limits, optimal, optimal_limits):
    """One table row for preset ``name``."""
    times, solved, ratios, unsolved_optimum = [], 0, [], 0
    for case in generate_cases(name, cases, seed):
        cache = DistanceCache(case.gmap)
        result = solve_ecbs(case.gmap, case.starts, case.goals, limits, distance_cache=cache)
        times.append(result.wall_time)
        solved += result.success
        if optimal and result.success:
            best = solve_cbs(case.gmap, case.starts, case.goals, optimal_limits,
                             distance_cache=cache)
            if best.success:
                ratios.append(result.sum_of_costs / best.sum_of_costs)
            else:
                unsolved_optimum += 1
    row = {
        "preset": name,
        "cases": cases,
        "success": f"{100.0 * solved / cases:.1f}%",
        "median_ms": f"{1000 * statistics.median(times):.1f}",
        "p95_ms": f"{1000 * percentile(times, PERCENTILE):.1f}",
        "max_ms": f"{1000 * max(times):.1f}",
        "soc_ratio": "",
    }
    if ratios:
        row["soc_ratio"] = (f"mean {statistics.mean(ratios):.4f}, max {max(ratios):.4f} "
                            f"({len(ratios)} cases"
                            + (f", CBS timed out on {unsolved_optimum}" if unsolved_optimum
                               else "") + ")")
    return row


def main(argv=None):
    """Run the benchmark and print the table."""
    config = load_config("expert")
    expert = expert_settings()
    bench = config["bench"]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=list(CATEGORY_1 + CATEGORY_2),
                        choices=list(PRESETS), metavar="PRESET",
                        help="presets to run (default: all of Table 1)")
    parser.add_argument("--cases", type=int, default=bench["cases"],
                        help="cases per preset (default %(default)s)")
    parser.add_argument("--seed", type=int, default=bench["seed"])
    parser.add_argument("--time-limit", type=float, default=expert.ecbs.time_limit_s,
                        help="ECBS seconds per case (default %(default)s)")
    parser.add_argument("--optimal-presets", nargs="*", default=bench["optimal_presets"],
                        metavar="PRESET", help="presets that also get CBS's optimum")
    parser.add_argument("--optimal-time-limit", type=float,
                        default=bench["optimal_time_limit_s"],
                        help="CBS seconds per case (default %(default)s)")
    args = parser.parse_args(argv)
    print(f"ECBS w={expert.ecbs.w}, time limit {args.time_limit:g} s, seed {args.seed}, "
          f"Python {platform.python_version()} on {platform.machine()}")
    columns = ("preset", "cases", "success", "median_ms", "p95_ms", "max_ms", "soc_ratio")
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns))
    for name in args.presets:
        row = bench_preset(name, args.cases, args.seed, expert.ecbs.within(args.time_limit),
                           name in args.optimal_presets,
                           expert.cbs.within(args.optimal_time_limit))
        print("| " + " | ".join(str(row[c]) for c in columns) + " |", flush=True)


if __name__ == "__main__":
    main()
