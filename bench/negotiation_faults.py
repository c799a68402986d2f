"""Fault runs of negotiated arbitration over ROS: robots killed, stopped and slowed.

Each run starts grid_sim (``arbitration:=negotiated``) and the agents of one dense
case on a fresh loopback domain, three victims in processes of their own: at a
random early step one is SIGKILLed, one SIGSTOPped for a random while (it wakes up
with stale messages), and one made slow (stopped and continued in turns).  Per
run: steps, exit code, how many robots missed a step deadline at least once, the
moves grid_sim had to refuse as conflicts between reported moves (any is a bug of
the protocol) and those held because a robot they followed reported too late, and
whether the trajectories are valid
(:func:`gatgs_ros.core.validate.first_violation`).  Exits 1 unless every run
ended with a result, no move was refused and every trajectory set is valid.

    PYTHONPATH=. python bench/negotiation_faults.py --runs 20
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gatgs_ros.core.validate import first_violation  # noqa: E402
from gatgs_ros.presets import generate_cases  # noqa: E402
from gatgs_ros.ros.domains import take_free_domain  # noqa: E402
from gatgs_ros.ros.launcher import FleetLauncher  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
BIN = Path(os.environ.get("GATGS_VENV", REPO / ".venv")) / "lib" / "gatgs_ros"


def fault_run(index: int, args, folder: Path) -> dict:
    """One episode with three victims; return what happened."""
    rng = random.Random(index)
    case_index = index % args.cases
    case = generate_cases(args.preset, case_index + 1, args.seed)[case_index]
    n = case.num_agents
    killed, stopped, slow = rng.sample(range(n), 3)
    domain, lock = take_free_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    case_args = {"preset": args.preset, "seed": args.seed, "case_index": case_index}
    sim = {"arbitration": "negotiated", "time_limit": args.horizon, "step_deadline_s": 3.0,
           "log_progress_every": 1}
    agent = {"variant": args.variant, "negotiation_timeout_s": args.timeout}
    with lock, FleetLauncher(folder, case_args, sim, agent, bin_dir=BIN, env=env) as fleet:
        grid = fleet.start_sim()
        procs = {tag: fleet.start_agents([r], tag=tag)
                 for tag, r in (("killed", killed), ("stopped", stopped), ("slow", slow))}
        fleet.start_agents([r for r in range(n) if r not in (killed, stopped, slow)])
        grid.wait_for(rf"step {rng.randint(1, 5)}:", timeout=300)
        procs["killed"].kill(signal.SIGKILL)
        procs["stopped"].kill(signal.SIGSTOP)
        wake = time.monotonic() + rng.uniform(1.0, 6.0)
        for _ in range(rng.randint(2, 8)):
            procs["slow"].kill(signal.SIGSTOP)
            time.sleep(rng.uniform(0.1, 0.6))
            procs["slow"].kill(signal.SIGCONT)
            time.sleep(rng.uniform(0.1, 0.6))
        time.sleep(max(0.0, wake - time.monotonic()))
        procs["stopped"].kill(signal.SIGCONT)
        code = fleet.wait_sim(timeout=600)
        result = fleet.result()
    paths = [[tuple(c) for c in p] for p in result["paths"]]
    negotiation = result["negotiation"]
    return {"run": index, "case_index": case_index, "victims": [killed, stopped, slow],
            "code": code, "steps": result["steps"],
            "lost": [x["robot"] for x in result["lost_robots"]],
            "refused": negotiation["refused_moves"], "held": negotiation["held_by_late"],
            "valid": first_violation(case.gmap, paths, case.starts) is None,
            "at_goal": sum(p[-1] == tuple(g) for p, g in zip(paths, case.goals)),
            "messages": negotiation["messages"]}


def main() -> int:
    """Run the fault runs; print one Markdown row each and the verdict."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--preset", default="dense_20x20_64")
    parser.add_argument("--cases", type=int, default=5, help="runs cycle over this many cases")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--horizon", type=int, default=20)
    parser.add_argument("--variant", default="pibt")
    parser.add_argument("--timeout", type=float, default=0.3,
                        help="the agents' negotiation_timeout_s")
    parser.add_argument("--json", help="also write every run to this file")
    args = parser.parse_args()
    print(f"bench/negotiation_faults.py, {time.strftime('%Y-%m-%d')}, {os.cpu_count()} CPUs, "
          f"{args.preset} seed {args.seed}, variant {args.variant}, horizon {args.horizon}, "
          f"negotiation_timeout_s {args.timeout}\n")
    print("| run | case | killed, stopped, slow | exit | steps | robots late at least once | "
          "refused moves | moves held by a late robot | valid paths | at goal | "
          "negotiation messages |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for index in range(args.runs):
        with tempfile.TemporaryDirectory(prefix="gatgs_faults_") as tmp:
            row = fault_run(index, args, Path(tmp))
        rows.append(row)
        print(f"| {index} | {row['case_index']} | {row['victims']} | {row['code']} | "
              f"{row['steps']} | {len(row['lost'])} | {row['refused']} | {row['held']} | "
              f"{'yes' if row['valid'] else 'NO'} | {row['at_goal']} | {row['messages']} |",
              flush=True)
    good = all(r["code"] in (0, 1) and r["refused"] == 0 and r["valid"] for r in rows)
    print(f"\n{len(rows)} runs: {sum(r['refused'] for r in rows)} moves refused, "
          f"{sum(not r['valid'] for r in rows)} with invalid paths, every run ended with a "
          f"result: {all(r['code'] in (0, 1) for r in rows)}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0 if good else 1


if __name__ == "__main__":
    sys.exit(main())
