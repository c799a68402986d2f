"""Benchmark of training (speed is measured here, not in tests).

Per variant (default GAT-GS, the slowest: it selects whom to ask with extra
CNN passes), on the training split of an expert dataset:

* **Observations**: building every team step's inputs from the expert
  trajectories (:class:`gatgs_ros.training.train.TrainingData`), once per run
  and again for each online-expert addition; team steps per second.
* **The epoch loop** (:func:`gatgs_ros.training.train.run_epoch`, the code
  training runs) over the first ``--batches`` minibatches of a shuffled epoch,
  from a fresh net, the fastest of ``--repeats`` passes (the machine's other
  load only slows a pass down): decisions (agent samples that carry a loss) per second,
  and where the time goes: ``selection`` (the counterfactual passes that
  choose ``S_i``), ``batch`` (minibatch assembly), ``cnn``,
  ``aggregation_mlp``, ``backward``, ``optimizer``.
* **Online expert and validation**: seconds per case of the rollouts (and
  the ECBS continuations of the failed ones) with the fresh net.

``--threads`` (default 1) sets torch's threads, so the numbers are per core.
``--request-sets candidates --selection-loss-weight 1`` times the recipe of the
shipped GAT-GS (no selection pass; the CNN also runs over every counterfactual).
Output is Markdown, ready for the README.

    PYTHONPATH=. python bench/training.py --data data/default --variants gat_gs gat_g
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from gatgs_ros.settings import sim_settings, train_config  # noqa: E402
from gatgs_ros.training import dataset as ds  # noqa: E402
from gatgs_ros.training import symmetry  # noqa: E402
from gatgs_ros.training.online_expert import run_check, validate  # noqa: E402
from gatgs_ros.training.timing import StageTimer  # noqa: E402
from gatgs_ros.training.train import (  # noqa: E402
    TrainingData, TrainingError, _checked_config, _inference_policy, _optimiser, run_epoch,
)

STAGES = ("selection", "batch", "cnn", "aggregation_mlp", "backward", "optimizer")


def bench_variant(name, data_dir, preset, batches, online_cases, overrides, repeats=1):
    """Return one row of measurements for variant ``name``."""
    t0 = time.perf_counter()
    data = TrainingData(data_dir, name)
    build_s = time.perf_counter() - t0
    cfg = _checked_config(name, train_config(preset, {"progress": False, **overrides}))
    sim = sim_settings()
    net, opt, _ = _optimiser(data.variant, cfg)
    bsz = int(cfg["batch_team_steps"])
    order = np.random.default_rng(0).permutation(len(data.samples))[:batches * bsz]
    turns = None
    if cfg.get("augment") == "symmetries":
        turns = np.random.default_rng(1).choice(symmetry.allowed(data.variant.fov), len(order))
    decisions = int(data.samples.frozen()["decide"][order].sum())
    run_epoch(net, opt, data.samples, order[:2 * bsz], cfg)  # warm-up
    timer, loop_s = None, float("inf")
    for _ in range(repeats):  # the fastest pass: the least disturbed by other load
        t, t0 = StageTimer(), time.perf_counter()
        run_epoch(net, opt, data.samples, order, cfg, t, turns=turns)
        if time.perf_counter() - t0 < loop_s:
            timer, loop_s = t, time.perf_counter() - t0
    cases = data.train_cases[:online_cases]
    t0 = time.perf_counter()
    run_check(_inference_policy(net, data.variant), cases, cfg["online_expert"], sim,
              data.distances, False)
    online_s = (time.perf_counter() - t0) / max(len(cases), 1)
    val = data.val_cases[:online_cases]
    t0 = time.perf_counter()
    validate(_inference_policy(net, data.variant), val, sim, data.distances, False)
    val_s = (time.perf_counter() - t0) / max(len(val), 1)
    settings = f"{cfg['batch_agents']}, {cfg['augment']}, {cfg['request_sets']}, " \
        f"{float(cfg['selection_loss_weight']):g}"
    return {"variant": name, "settings": settings,
            "team_steps": len(data.samples),
            "build_steps_per_s": len(data.samples) / build_s,
            "decisions_per_s": decisions / loop_s, "loop_s": loop_s,
            "stages": dict(timer.seconds), "online_s_per_case": online_s,
            "validation_s_per_case": val_s,
            "epoch_min": data.samples.decisions() / (decisions / loop_s) / 60}


def markdown(rows, args) -> str:
    """Return the README table of ``rows``."""
    lines = [f"Training benchmark ({time.strftime('%Y-%m-%d')}, {platform.processor() or 'cpu'}"
             f", {os.cpu_count()} cores, torch {torch.__version__}, {args.threads} thread(s), "
             f"dataset {args.data}, {args.batches} minibatches of preset {args.preset}, "
             f"fastest of {args.repeats} passes)", "",
             "| variant | batch agents, augment, request sets, selection loss | team steps "
             "| observations (team steps/s) "
             "| epoch loop (decisions/s)"
             " | epoch (min) | " + " | ".join(STAGES) + " | online expert (s/case) "
             "| validation (s/case) |",
             "|---" * (8 + len(STAGES)) + "|"]
    for r in rows:
        share = [f"{100 * r['stages'].get(s, 0.0) / r['loop_s']:.0f}%" for s in STAGES]
        lines.append(f"| {r['variant']} | {r['settings']} | {r['team_steps']} | "
                     f"{r['build_steps_per_s']:.0f} | "
                     f"{r['decisions_per_s']:.0f} | {r['epoch_min']:.1f} | "
                     + " | ".join(share)
                     + f" | {r['online_s_per_case']:.2f} | {r['validation_s_per_case']:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", default="data/default",
                        help="expert dataset folder (gatgs dataset --preset default)")
    parser.add_argument("--variants", nargs="+", default=["gat_gs"])
    parser.add_argument("--preset", default="default", help="training preset (batch size)")
    parser.add_argument("--batches", type=int, default=100, help="minibatches timed")
    parser.add_argument("--repeats", type=int, default=3,
                        help="passes over the timed minibatches; the fastest is reported")
    parser.add_argument("--online-cases", type=int, default=10,
                        help="cases of the online-expert and validation timing")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--batch-agents", choices=["needed", "all"], default=None,
                        help="training's batch_agents (default: config/training.yaml's)")
    parser.add_argument("--augment", choices=["none", "symmetries"], default=None,
                        help="training's augment (default: config/training.yaml's)")
    parser.add_argument("--request-sets", choices=["selection", "candidates"], default=None,
                        help="training's request_sets (default: config/training.yaml's)")
    parser.add_argument("--selection-loss-weight", type=float, default=None,
                        help="training's selection_loss_weight (with --request-sets "
                        "candidates: the shipped GAT-GS's recipe)")
    args = parser.parse_args(argv)
    overrides = {k: v for k, v in (("batch_agents", args.batch_agents),
                                   ("augment", args.augment),
                                   ("request_sets", args.request_sets),
                                   ("selection_loss_weight", args.selection_loss_weight))
                 if v is not None}
    if not (Path(args.data) / ds.CONFIG_FILE).is_file():
        parser.error(f"{args.data} holds no dataset (gatgs dataset --out {args.data})")
    try:  # bad combinations fail here, not after the samples are built
        for v in args.variants:
            _checked_config(v, args.preset, overrides)
    except (TrainingError, KeyError) as err:
        parser.error(str(err))
    torch.set_num_threads(args.threads)
    rows = [bench_variant(v, args.data, args.preset, args.batches, args.online_cases,
                          overrides, max(1, args.repeats)) for v in args.variants]
    print(markdown(rows, args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
