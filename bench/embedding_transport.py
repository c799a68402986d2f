"""Bytes and datagrams on the wire per step: embeddings in the service replies or on topics.

The agents' ``embedding_transport`` decides how an asked-for embedding reaches its
asker: inside the feature service's reply (``service``), or published once per
step on the server's ``/robot_<j>/embedding`` topic, the reply only saying yes
(``topic``).  Who asks whom is the same, and so are the trajectories.  This runs
the same cases both ways through the ROS nodes as lifelong episodes of
``--horizon`` steps (task seed 0: the robots keep moving and asking, so the
traffic per step is the steady state's, not a start-up's), one robot per process
(as on real robots), Fast DDS held to UDPv4 on loopback so that every byte the
fleet sends is counted on ``lo`` (nothing else may use loopback meanwhile): the
datagrams and bytes from step 1 to the end (discovery done) and for the whole run,
per step, with the feature requests and transfers grid_sim counts, the steps per
second, and whether both transports gave the same paths.

    python bench/embedding_transport.py --preset 20x20_10 --cases 3
    python bench/embedding_transport.py --preset 28x28_20 --cases 2 --variant gat_g

Output is Markdown.  Speed is measured here, not in tests.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gatgs_ros.core.episode_result import EpisodeResult  # noqa: E402
from gatgs_ros.policy.checkpoint import shipped_model_path  # noqa: E402
from gatgs_ros.presets import get_preset  # noqa: E402
from gatgs_ros.ros.domains import take_free_domain  # noqa: E402
from gatgs_ros.ros.launcher import FleetLauncher  # noqa: E402
from gatgs_ros.settings import load_variant  # noqa: E402

TRANSPORTS = ("service", "topic")
LO = Path("/sys/class/net/lo/statistics")


def loopback() -> tuple:
    """Return loopback's (bytes, datagrams) sent so far."""
    return int((LO / "tx_bytes").read_text()), int((LO / "tx_packets").read_text())


def episode(args, transport: str, index: int, folder: Path) -> dict:
    """Run case ``index`` with ``transport``; return its counts."""
    env = dict(os.environ, FASTDDS_BUILTIN_TRANSPORTS="UDPv4",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(args.domain))
    case = {"preset": args.preset, "seed": args.seed, "case_index": index}
    agent = {"variant": args.variant, "model": args.model, "inference": "numpy",
             "embedding_transport": transport}
    robots = get_preset(args.preset).num_agents
    params = {"log_progress_every": 1, "lifelong": True, "time_limit": args.horizon,
              "task_seed": 0}
    began = loopback()
    with FleetLauncher(folder, case, params, agent, env=env) as fleet:
        sim = fleet.start_sim()
        for k in range(0, robots, args.per_process):
            fleet.start_agents(range(k, min(robots, k + args.per_process)))
        first = sim.wait_for(r"step 1:", timeout=600)
        at_first = loopback()
        code = fleet.wait_sim(timeout=1800)
        end = loopback()
        if first is None or not fleet.result_file.is_file():
            raise RuntimeError(f"{transport} case {index}: no result (exit {code})\n"
                               + fleet.logs())
        result = EpisodeResult.from_json(fleet.result_file.read_text())
    steps = max(result.steps, 1)
    stepped = max(result.steps - 1, 1)
    return {"transport": transport, "index": index, "success": result.success,
            "steps": result.steps, "paths": result.paths,
            "bytes_per_step": (end[0] - at_first[0]) / stepped,
            "datagrams_per_step": (end[1] - at_first[1]) / stepped,
            "total_bytes_per_step": (end[0] - began[0]) / steps,
            "requests_per_step": result.runtime["requests"]["sent"] / steps,
            "transfers_per_step": result.comm_frequency / steps,
            "failed": result.runtime["requests"]["failed"],
            "steps_per_s": result.runtime["wall"]["steps_per_s"]}


def main(argv=None) -> int:
    """Run every case both ways and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="20x20_10")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cases", type=int, default=3)
    ap.add_argument("--variant", default="gat_gs")
    ap.add_argument("--model", default=None, help="checkpoint (default: the shipped one)")
    ap.add_argument("--per-process", type=int, default=1, help="robots per agent process")
    ap.add_argument("--horizon", type=int, default=200, help="steps of each episode")
    args = ap.parse_args(argv)
    if min(args.cases, args.per_process, args.horizon) <= 0:
        print("embedding_transport.py: error: --cases, --per-process and --horizon must be "
              "positive",
              file=sys.stderr)
        return 2
    args.model = args.model or str(shipped_model_path(load_variant(args.variant).weights))
    args.domain, lock = take_free_domain()
    rows = []
    with tempfile.TemporaryDirectory(prefix="gatgs_transport_") as tmp:
        for index in range(args.cases):
            for transport in TRANSPORTS:
                row = episode(args, transport, index, Path(tmp) / f"{transport}_{index}")
                rows.append(row)
                print(f"case {index} {transport}: {row['steps']} steps, "
                      f"{row['bytes_per_step']:.0f} B/step", file=sys.stderr, flush=True)
    lock.close()
    same = sum(1 for i in range(args.cases)
               if rows[2 * i]["paths"] == rows[2 * i + 1]["paths"])
    print(f"bench/embedding_transport.py, {time.strftime('%Y-%m-%d')}, {args.preset} seed "
          f"{args.seed}, {args.cases} cases of {args.horizon} lifelong steps, {args.variant} "
          f"({Path(args.model).name}, numpy inference), {args.per_process} robot(s) a "
          f"process, UDPv4 on loopback; same paths both ways in {same} of {args.cases} "
          "cases\n")
    print("| transport | steps/s (median) | feature requests / step | transfers / step "
          "| datagrams / step | kB / step (steps) | kB / step (whole run) | failed |")
    print("|---|---|---|---|---|---|---|---|")
    for transport in TRANSPORTS:
        mine = [r for r in rows if r["transport"] == transport]

        def mean(key):
            return statistics.fmean(r[key] for r in mine)
        print(f"| {transport} | {statistics.median(r['steps_per_s'] for r in mine):.1f} "
              f"| {mean('requests_per_step'):.1f} | {mean('transfers_per_step'):.1f} "
              f"| {mean('datagrams_per_step'):.0f} | {mean('bytes_per_step') / 1e3:.1f} "
              f"| {mean('total_bytes_per_step') / 1e3:.1f} | {sum(r['failed'] for r in mine)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
