"""Benchmark of negotiated PIBT against the central arbiter, in process.

Every step of every episode is arbitrated twice, by a central
:class:`gatgs_ros.core.arbiter.Arbiter` and by a negotiated one (the robots'
protocol, :mod:`gatgs_ros.core.negotiation`), and the two answers are compared;
the episode goes on with the central one.  Per preset and method (GAT-GS +
CS-PIBT, the ``pibt`` baseline): steps checked, steps that differed (any is a
bug: the script exits 1), messages per robot per step (mean, 99th percentile,
maximum; a broadcast to the neighbours is one message), the busiest kinds, rounds
per step (messages that wait on each other; median and maximum), clusters per
step, and the milliseconds per step of each arbiter in this process.

``--horizon`` caps each episode (no expert solve); an episode also ends when every
robot is home.

    PYTHONPATH=. python bench/negotiation.py --presets 20x20_10 dense_20x20_64 --cases 5
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import torch  # noqa: E402

from gatgs_ros.core.arbiter import NEGOTIATED, Arbiter  # noqa: E402
from gatgs_ros.core.astar import DistanceCache  # noqa: E402
from gatgs_ros.core.metrics import percentile  # noqa: E402
from gatgs_ros.core.shielding import apply_actions  # noqa: E402
from gatgs_ros.policy.api import Planner, Policy  # noqa: E402
from gatgs_ros.policy.baseline import BaselinePlanner  # noqa: E402
from gatgs_ros.presets import GROUPS, generate_cases  # noqa: E402
from gatgs_ros.settings import sim_settings  # noqa: E402

SIM = sim_settings()


class CheckedArbiter:
    """Arbitrate each step centrally and negotiated; keep the central moves, count both."""

    def __init__(self, settings, gmap, goals, distances):
        self.central = Arbiter(settings, gmap, goals, distances)
        self.negotiated = Arbiter(replace(settings, arbitration=NEGOTIATED), gmap, goals,
                                  distances)
        self.kind, self.settings = self.central.kind, settings
        self.steps = self.differed = 0
        self.ms = {"central": [], "negotiated": []}

    def set_goal(self, robot, goal, position):
        """Both arbiters take the new goal."""
        self.central.set_goal(robot, goal, position)
        self.negotiated.set_goal(robot, goal, position)

    def resolve(self, positions, actions, preferences=None):
        """Return the central answer, after checking the negotiated one against it."""
        answers = {}
        for name in ("central", "negotiated"):
            began = time.perf_counter()
            answers[name] = getattr(self, name).resolve(positions, actions, preferences)
            self.ms[name].append((time.perf_counter() - began) * 1e3)
        self.steps += 1
        self.differed += answers["central"] != answers["negotiated"]
        return answers["central"]


def run_episode(case, policy, horizon):
    """Roll one episode out under a :class:`CheckedArbiter`; return the arbiter."""
    distances = DistanceCache(case.gmap)
    shielding = SIM.shielding
    if policy is None:
        planner = BaselinePlanner(case.gmap, case.goals, distances, shielding)
        settings = planner.arbiter.settings
    else:
        planner = Planner(policy, case.gmap, case.goals, shielding, distances)
        settings = shielding
    planner.arbiter = CheckedArbiter(settings, case.gmap, list(case.goals), distances)
    positions, goals = list(case.starts), list(case.goals)
    for _ in range(horizon):
        if positions == goals:
            break
        positions = apply_actions(positions, planner.step(positions).actions)
    return planner.arbiter


def main() -> int:
    """Check and measure; print one Markdown row per preset and method."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["category_1", "category_2", "dense"])
    parser.add_argument("--cases", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--horizon", type=int, default=256)
    parser.add_argument("--methods", nargs="+", choices=("gat_gs", "pibt"),
                        default=["gat_gs", "pibt"])
    parser.add_argument("--model", default="models/gat_gs.pt")
    args = parser.parse_args()
    torch.set_num_threads(1)
    policy = Policy.load(args.model) if "gat_gs" in args.methods else None
    print(f"bench/negotiation.py, {time.strftime('%Y-%m-%d')}, {platform.machine()}, "
          f"{os.cpu_count()} cores, Python {platform.python_version()}, model {args.model}, "
          f"seed {args.seed}, {args.cases} cases, horizon {args.horizon}\n")
    print("| preset | method | steps | differed | msgs/robot/step mean | p99 | max | "
          "busiest kinds (max per robot) | rounds/step median | max | clusters/step | "
          "central ms/step | negotiated ms/step |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    differed = 0
    presets = [p for name in args.presets for p in GROUPS.get(name, (name,))]
    for preset in presets:
        for method in args.methods:
            steps, diff, per_robot, rounds, clusters = 0, 0, [], [], []
            kinds, ms = Counter(), {"central": [], "negotiated": []}
            for case in generate_cases(preset, args.cases, args.seed):
                arbiter = run_episode(case, policy if method == "gat_gs" else None,
                                      args.horizon)
                steps, diff = steps + arbiter.steps, diff + arbiter.differed
                for name in ms:
                    ms[name] += arbiter.ms[name]
                for tally in arbiter.negotiated.messages:
                    per_robot += tally.per_robot()
                    rounds.append(tally.rounds)
                    clusters.append(tally.clusters)
                    for kind, sent in tally.sent.items():
                        kinds[kind] = max(kinds[kind], max(sent))
            differed += diff
            busiest = ", ".join(f"{k} {v}" for k, v in kinds.most_common(3))
            print(f"| {preset} | {method} | {steps} | {diff} | "
                  f"{statistics.mean(per_robot):.2f} | {percentile(per_robot, 0.99):.0f} | "
                  f"{max(per_robot)} | {busiest} | {statistics.median(rounds):.0f} | "
                  f"{max(rounds)} | {statistics.mean(clusters):.1f} | "
                  f"{statistics.median(ms['central']):.2f} | "
                  f"{statistics.median(ms['negotiated']):.2f} |", flush=True)
    return 1 if differed else 0


if __name__ == "__main__":
    sys.exit(main())
