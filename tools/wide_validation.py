"""Validation success of checkpoints on cases of every validation map: the check before shipping.

Runs made before 2026-12-18 validate on the first ``validation.cases`` (100)
solved validation cases, which on the paper's data are the cases of its first
two validation maps (60 cases a map), so two checkpoints whose validation
differs by a few cases may differ only on those maps; later runs spread their
100 over every map.  This takes every ``--every``-th solved case of each
validation map, leaving out the ones either kind of run validates on, and
rolls each checkpoint out on them with training's own ``validate`` (the
paper's idle shield by default) and the variant as it is deployed (strategy
switching on, unless the variant turns it off).  No test-split case is read.

    PYTHONPATH=. python tools/wide_validation.py --data data/paper \
        --variant gat_gs models/gat_gs.pt runs/<run>/best.pt
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gatgs_ros.policy.api import Policy  # noqa: E402
from gatgs_ros.settings import load_variant, sim_settings, train_config  # noqa: E402
from gatgs_ros.training import dataset as ds  # noqa: E402
from gatgs_ros.training.online_expert import ExpertCase, validate  # noqa: E402
from gatgs_ros.training.train import (  # noqa: E402
    VALIDATION_PICKS, validation_cases,
)


def wide_cases(data_dir, every: int, skip: int):
    """Every ``every``-th solved case of each validation map, but none training validates on.

    Training validates on ``skip`` of the solved validation cases, in the order
    they are read here, picked by the run's :data:`VALIDATION_PICKS` entry;
    the cases of every pick are left out.
    """
    found = [(shard, n, k) for shard in ds.iter_shards(data_dir, "validation")
             for n, k in enumerate(shard.solved())]
    order = list(range(len(found)))
    taken = {i for pick in VALIDATION_PICKS for i in validation_cases(order, skip, pick)}
    return [ExpertCase(shard.index, shard.case(k), shard.expert_paths(k),
                       shard.expert_actions(k))
            for i, (shard, n, k) in enumerate(found) if n % every == 0 and i not in taken]


def main(argv=None) -> int:
    """Print one JSON line per checkpoint: its success and mean ``f_v`` on the wide cases."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs="+", help="checkpoint files to compare")
    ap.add_argument("--data", required=True, help="expert dataset folder (gatgs dataset)")
    ap.add_argument("--variant", default="gat_gs", help="variant to roll out (default gat_gs)")
    ap.add_argument("--every", type=int, default=10,
                    help="take every N-th solved case of each map (default 10)")
    ap.add_argument("--shield", choices=("idle", "pibt"), default="idle")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.every < 1:
        ap.error(f"--every must be at least 1, got {args.every}")
    try:
        variant = load_variant(args.variant)
        skip = int(train_config()["validation"]["cases"])
        cases = wide_cases(args.data, args.every, skip)
        policies = [Policy.load(path, variant) for path in args.checkpoints]
        if not cases:
            raise ValueError(f"{args.data} has no solved validation case that training "
                             "does not validate on")
    except (KeyError, OSError, ValueError) as err:  # CheckpointError, DatasetError among them
        why = err.args[0] if isinstance(err, KeyError) else err  # no quotes around it
        print(f"wide_validation.py: error: {why}", file=sys.stderr)
        return 2
    distances = {}  # the maps' BFS fields, built once for every checkpoint
    sim = sim_settings()
    for path, policy in zip(args.checkpoints, policies):
        metrics = validate(policy, cases, sim, distances, not args.no_progress, args.shield)
        print(json.dumps({"checkpoint": path, **metrics}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
