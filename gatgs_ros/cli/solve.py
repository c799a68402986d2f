"""``gatgs solve``: run the expert (ECBS) or plain CBS on a MovingAI map and scenario.

The map and scenario are the field's standard files, so benchmark instances
from elsewhere work as they are (a start may lie on another agent's goal).  A
solved instance writes a solution JSON (``--out``) and exits 0; an unsolved
one names the reason and exits 1; bad input is one line and exit 2.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from gatgs_ros.cli.main import EXIT_FAILED, EXIT_OK, UsageError, finite_float
from gatgs_ros.core.cases import InvalidCaseError
from gatgs_ros.core.cbs import solve_cbs
from gatgs_ros.core.ecbs import solve_ecbs
from gatgs_ros.core.movingai import load_case, write_solution
from gatgs_ros.settings import expert_settings

SOLVERS = ("ecbs", "cbs")


def register(subparsers):
    """Add the ``solve`` subcommand."""
    defaults = expert_settings()
    parser = subparsers.add_parser(
        "solve", help="solve a MovingAI map + scenario with ECBS or CBS",
        description="Solve the first N agents of a MovingAI scenario.")
    parser.add_argument("--map", required=True, help="MovingAI .map file")
    parser.add_argument("--scen", required=True, help="MovingAI .scen file")
    parser.add_argument("--agents", type=int, default=None,
                        help="use the scenario's first N agents (default: all)")
    parser.add_argument("--solver", choices=SOLVERS, default=SOLVERS[0],
                        help="ecbs (bounded suboptimal, the expert) or cbs (optimal)")
    parser.add_argument("--w", type=finite_float, default=defaults.ecbs.w,
                        help="ECBS suboptimality bound (default %(default)s)")
    parser.add_argument("--time-limit", type=finite_float, default=None,
                        help="seconds before giving up (default: config/expert.yaml)")
    parser.add_argument("--node-limit", type=int, default=None,
                        help="high-level nodes before giving up (default: config/expert.yaml)")
    parser.add_argument("--out", default=None, help="write the solution JSON here")
    parser.set_defaults(func=run)


def _load(args):
    for flag, path in (("--map", args.map), ("--scen", args.scen)):
        if not Path(path).is_file():
            raise UsageError(f"{flag}: file not found: {path}")
    if args.agents is not None and args.agents <= 0:
        raise UsageError(f"--agents must be positive, got {args.agents}")
    try:
        return load_case(args.map, args.scen, args.agents, allow_overlap=True)
    except InvalidCaseError as err:
        raise UsageError(f"invalid case: {err}") from None
    except ValueError as err:
        raise UsageError(str(err)) from None


def run(args) -> int:
    """Solve, report one summary line, write the solution."""
    if args.w < 1.0:
        raise UsageError(f"--w must be at least 1, got {args.w}")
    if args.time_limit is not None and args.time_limit <= 0:
        raise UsageError(f"--time-limit must be positive, got {args.time_limit}")
    if args.node_limit is not None and args.node_limit <= 0:
        raise UsageError(f"--node-limit must be positive, got {args.node_limit}")
    if args.out and not Path(args.out).resolve().parent.is_dir():
        raise UsageError(f"--out: folder of {args.out} does not exist")
    case = _load(args)
    expert = expert_settings()
    solve, limits = ((solve_ecbs, replace(expert.ecbs, w=args.w)) if args.solver == "ecbs"
                     else (solve_cbs, expert.cbs))
    limits = limits.within(args.time_limit)
    if args.node_limit is not None:
        limits = replace(limits, node_limit=args.node_limit)
    result = solve(case.gmap, case.starts, case.goals, limits)
    if not result.success:
        print(f"gatgs solve: no solution ({result.reason}) for {case.num_agents} agents "
              f"after {result.wall_time:.2f} s and {result.expanded} nodes", file=sys.stderr)
        return EXIT_FAILED
    if args.out:
        try:
            write_solution(args.out, Path(args.map).name, args.solver, result.paths,
                           case.goals)
        except OSError as err:
            raise UsageError(f"--out: cannot write {args.out}: {err.strerror}") from None
    print(f"solved {case.num_agents} agents with {args.solver}: sum of costs "
          f"{result.sum_of_costs} (lower bound {result.lower_bound}), "
          f"{result.wall_time:.3f} s, {result.expanded} nodes expanded")
    return EXIT_OK
