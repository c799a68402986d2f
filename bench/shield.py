"""Benchmark of the shields (speed is measured here, not in tests).

Per preset (default 65x65_100, 100 robots):

* **The shield's own cost per step**: the states and preference orders of real
  GAT-GS + CS-PIBT episodes are recorded, then every step is shielded again
  in a tight loop, by a fresh :class:`gatgs_ros.core.arbiter.Arbiter` of each
  kind (``pibt``: priorities and PIBT with swap and hindrance; ``noswap``: plain
  PIBT, neither; ``idle``: the paper's shield on the same steps' proposed
  actions).  Median and 95th percentile in ms.
* **Whole episodes in-process** (:func:`gatgs_ros.policy.simulator.simulate`,
  expert solve not timed) under idle and pibt: wall seconds per episode and
  success, so the CS-PIBT episode can be set beside the paper's.

``--horizon N`` runs every episode at most N steps and solves no expert (the dense
presets: ECBS rarely solves them).

    PYTHONPATH=. python bench/shield.py --presets 65x65_100 --cases 3
    PYTHONPATH=. python bench/shield.py --presets dense_warehouse_190 --cases 2 --horizon 128
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import torch  # noqa: E402

from gatgs_ros.core.arbiter import Arbiter, ShieldSettings  # noqa: E402
from gatgs_ros.core.astar import DistanceCache  # noqa: E402
from gatgs_ros.presets import generate_cases  # noqa: E402
from gatgs_ros.core.metrics import percentile  # noqa: E402
from gatgs_ros.core.reference import episode_time_limit, expert_reference  # noqa: E402
from gatgs_ros.core.shielding import apply_actions  # noqa: E402
from gatgs_ros.evaluation.rows import ROW_SHIELDS  # noqa: E402
from gatgs_ros.policy.api import Planner, Policy  # noqa: E402
from gatgs_ros.policy.simulator import simulate  # noqa: E402
from gatgs_ros.settings import sim_settings  # noqa: E402


# The shields timed per step: name -> the overrides of its bench row.
TIMED = {name: ROW_SHIELDS[name] for name in ("pibt", "noswap", "idle")}


SIM = sim_settings()


def _settings(overrides) -> ShieldSettings:
    return SIM.with_shielding(overrides).shielding


def record_steps(case, policy, limit, distances):
    """Roll GAT-GS + CS-PIBT out; return each step's (positions, proposed, preferences)."""
    planner = Planner(policy, case.gmap, case.goals, _settings(ROW_SHIELDS["pibt"]), distances)
    positions, steps = list(case.starts), []
    for _ in range(limit):
        if positions == list(case.goals):
            break
        step = planner.step(positions)
        steps.append((positions, step.proposed, step.preferences))
        positions = apply_actions(positions, step.actions)
    return steps


def time_shield(case, steps, settings, distances, repeat):
    """Milliseconds of :meth:`Arbiter.resolve` per step, over ``repeat`` replays."""
    times = []
    for _ in range(repeat):
        arbiter = Arbiter(settings, case.gmap, case.goals, distances)
        for positions, proposed, prefs in steps:
            began = time.perf_counter()
            arbiter.resolve(positions, proposed, prefs)
            times.append((time.perf_counter() - began) * 1e3)
    return times


def main() -> int:
    """Record, replay and time; print the Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["65x65_100"])
    parser.add_argument("--cases", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=3, help="replays of each episode's steps")
    parser.add_argument("--model", default="models/gat_gs.pt")
    parser.add_argument("--horizon", type=int, default=None,
                        help="steps per episode, no expert solve (default: the expert's rule)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    policy = Policy.load(args.model)
    rule = SIM.shielding.rule
    print(f"bench/shield.py, {time.strftime('%Y-%m-%d')}, {platform.machine()}, "
          f"{os.cpu_count()} cores, Python {platform.python_version()}, model {args.model}, "
          f"preferences {rule.kind} (T={rule.temperature:g})\n")
    print("| preset | robots | steps timed | PIBT ms/step median | p95 | plain PIBT (no swap, "
          "no hindrance) median | p95 | idle ms/step median | p95 | episode s idle | "
          "episode s pibt | success idle | success pibt |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for preset in args.presets:
        ms = {name: [] for name in TIMED}
        wall, success = {"idle": [], "pibt": []}, {"idle": 0, "pibt": 0}
        cases = generate_cases(preset, args.cases, args.seed)
        for case in cases:
            distances = DistanceCache(case.gmap)
            expert = None if args.horizon else expert_reference(case, SIM.expert, distances)
            limit = args.horizon or episode_time_limit(case, expert, distances,
                                                       SIM.time_limit)[0]
            steps = record_steps(case, policy, limit, distances)
            for name, overrides in TIMED.items():
                ms[name] += time_shield(case, steps, _settings(overrides),
                                        distances, args.repeat)
            for shield in ("idle", "pibt"):
                res = simulate(case, policy, time_limit=args.horizon, expert=expert,
                               distances=distances,
                               settings=SIM.with_shielding({"shield": shield}))
                wall[shield].append(res.wall_time)
                success[shield] += res.success
        cells = " | ".join(f"{statistics.median(ms[n]):.3f} | {percentile(ms[n], 0.95):.3f}"
                           for n in TIMED)
        print(f"| {preset} | {cases[0].num_agents} | {len(ms['pibt'])} | {cells} | "
              f"{statistics.mean(wall['idle']):.2f} | {statistics.mean(wall['pibt']):.2f} | "
              f"{success['idle']}/{len(cases)} | {success['pibt']}/{len(cases)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
