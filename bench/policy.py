"""Benchmark of the policy (speed is measured here, not in tests).

Two numbers per preset (default 20x20_10 and 65x65_100):

* **One agent, one decision**, as a ROS agent node makes it: ``AgentBrain.think``
  (observation, CNN embedding of its own observation and its counterfactuals,
  selection) plus ``AgentBrain.decide`` (GAT step over the replies, MLP), on
  states sampled from a real rollout, with the embedding cache off.  Median
  and 95th percentile in ms, over all sampled states and over those with at
  least one counterfactual; target median <= 2 ms.
* **Batched simulator episodes**: :func:`gatgs_ros.policy.simulator.simulate`
  with the expert's 3x-makespan limit (the expert solve is not timed); wall
  seconds (and process CPU seconds: on a shared machine the wall time includes
  waiting for a core) per episode and agent decisions per second; target
  <= 10 s for one 65x65/100 episode.

Without ``--model`` an untrained net with ``--gain`` (default 8, so its
actions react to its neighbours and the counterfactual path is exercised) is
used: it rarely reaches its goals, so episodes run to the time limit, the
slowest case.  Output is Markdown, ready for the README.

    PYTHONPATH=. python bench/policy.py --presets 20x20_10 65x65_100 --episodes 2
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

import numpy as np  # noqa: E402
import torch  # noqa: E402

from gatgs_ros.core.astar import DistanceCache  # noqa: E402
from gatgs_ros.presets import generate_cases  # noqa: E402
from gatgs_ros.core.metrics import percentile  # noqa: E402
from gatgs_ros.core.shielding import apply_actions  # noqa: E402
from gatgs_ros.policy.api import AgentBrain, Planner, Policy  # noqa: E402
from gatgs_ros.policy.observation import visible_neighbours  # noqa: E402
from gatgs_ros.core.reference import expert_reference  # noqa: E402
from gatgs_ros.policy.simulator import simulate  # noqa: E402
from gatgs_ros.settings import load_variant, sim_settings  # noqa: E402

SIM = sim_settings()


def make_policy(args, cache=True):
    """Return the benchmarked policy (checkpoint or untrained), embedding cache on or off."""
    overrides = {} if cache else {"inference": {"embedding_cache": 0}}
    variant = load_variant(args.variant, overrides)
    if args.model:
        return Policy.load(args.model, variant)
    return Policy.untrained(variant, seed=args.seed, gain=args.gain)


def one_agent(args, preset):
    """Time single-agent decisions on states of a rollout; returns (all, with_cf) in ms."""
    case = generate_cases(preset, 1, args.seed)[0]
    policy = make_policy(args, cache=False)
    planner = Planner(policy, case.gmap, case.goals, SIM.shielding)
    distances = DistanceCache(case.gmap)
    positions = list(case.starts)
    rng = np.random.default_rng(args.seed)
    times, with_cf = [], []
    for _ in range(args.steps):
        seen = visible_neighbours(positions, policy.variant.fov)
        feats = {}
        step = planner.step(positions)
        for b in planner.brains:
            feats[b.agent_id] = b.feature_array
        for i in rng.choice(len(positions), size=min(4, len(positions)), replace=False):
            brain = AgentBrain(policy, case.gmap, case.goals[i], int(i), distances)
            brain.static_path(positions[i])  # the A* path is cached across steps
            began = time.perf_counter()
            requests = brain.think(positions[i], seen[i])
            brain.decide({j: feats[j] for j in requests})
            ms = (time.perf_counter() - began) * 1e3
            times.append(ms)
            if brain.candidates:
                with_cf.append(ms)
        positions = apply_actions(positions, step.actions)
    return times, with_cf


def episodes(args, preset):
    """Run seeded episodes; returns [(wall s, steps, decisions/s, cache hit rate, CPU s)]."""
    rows = []
    for case in generate_cases(preset, args.episodes, args.seed):
        distances = DistanceCache(case.gmap)
        expert = expert_reference(case, SIM.expert, distances)
        policy = make_policy(args)
        cpu = time.process_time()
        res = simulate(case, policy, expert=expert, distances=distances, settings=SIM)
        cpu = time.process_time() - cpu
        decisions = res.steps * case.num_agents
        hits = policy.cache_hits / max(1, policy.cache_hits + policy.cache_misses)
        rows.append((res.wall_time, res.steps, decisions / max(res.wall_time, 1e-9), hits,
                     cpu))
    return rows


def main(argv=None):
    """Print the Markdown tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["20x20_10", "65x65_100"])
    parser.add_argument("--variant", default="gat_gs")
    parser.add_argument("--model", default=None, help="checkpoint (default: untrained)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--gain", type=float, default=8.0)
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--steps", type=int, default=30,
                        help="rollout steps sampled for the one-agent timing")
    args = parser.parse_args(argv)
    if SIM.torch_threads:
        torch.set_num_threads(SIM.torch_threads)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"policy benchmark: variant {args.variant}, "
          f"{'model ' + args.model if args.model else f'untrained (gain {args.gain})'}, "
          f"{platform.processor() or platform.machine()}, torch {torch.__version__}, "
          f"{torch.get_num_threads()} thread(s), {os.cpu_count()} CPUs, load {load:.1f}\n")
    print("| preset | one-agent decision median ms | p95 ms | with counterfactuals: median ms "
          "| samples | episode wall s (each) | CPU s | steps | decisions/s | cache hits |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for preset in args.presets:
        times, with_cf = one_agent(args, preset)
        rows = episodes(args, preset)
        cf = f"{statistics.median(with_cf):.2f} ({len(with_cf)})" if with_cf else "-"
        print(f"| {preset} | {statistics.median(times):.2f} | {percentile(times, 0.95):.2f} | "
              f"{cf} | {len(times)} | {', '.join(f'{r[0]:.2f}' for r in rows)} | "
              f"{', '.join(f'{r[4]:.2f}' for r in rows)} | "
              f"{', '.join(str(r[1]) for r in rows)} | "
              f"{statistics.mean(r[2] for r in rows):.0f} | "
              f"{statistics.mean(r[3] for r in rows):.0%} |")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
