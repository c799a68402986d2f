"""Imitation learning of a policy variant (paper sections 4.6, 5.1), resumable.

One run lives in one folder (``runs/NAME``)::

    run.json       what the run is (variant, dataset identity and the digest of its
                   expert solutions, resolved config)
    state.pt       everything needed to resume exactly: model, optimiser,
                   scheduler, RNG states, epoch, best validation so far
    additions.npz  the trajectories the online expert added (rebuilt on resume)
    last.pt        policy checkpoint after the last epoch
    best.pt        policy checkpoint with the best validation success so far
    log.csv        one row per epoch: loss, accuracy, dataset size, validation
    log.png        the same, plotted

``last.pt`` and ``best.pt`` are :mod:`gatgs_ros.policy.checkpoint` files whose
``meta`` holds the training config, a dataset summary and the validation
metrics; :meth:`gatgs_ros.policy.api.Policy.load` reads them.

The loss is the cross-entropy of Eq. 11 between the net's logits and the
expert actions of the agents that decide, averaged over them, with the
standard torch model (:class:`gatgs_ros.policy.model.PolicyNet`) in train
mode.  Validation and the online expert roll the policy out with the real
simulator, so the success they measure is the one ``gatgs eval`` sees.
"""

from __future__ import annotations

import copy
import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from gatgs_ros.core.arbiter import IDLE
from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.episode_settings import SimSettings
from gatgs_ros.policy.api import Policy
from gatgs_ros.policy.checkpoint import (
    CheckpointError, file_sha256, load_checkpoint, save_checkpoint,
)
from gatgs_ros.policy.model import build_net
from gatgs_ros.policy.variants import GAT
from gatgs_ros.settings import load_variant

from . import dataset as ds
from . import run_files, symmetry
from .run_files import TrainingError
from .online_expert import ExpertCase, Report, Trajectory, run_check, validate
from .samples import (
    COUNTERFACTUAL, SampleSet, add_trajectory, make_batch, selection_policy,
    training_variant,
)
from .timing import StageTimer

# Whom a GAT-GS/GAT-S agent hears in training: "selection" = S_i chosen with the
# current net, as at inference; "candidates" = every quadrant agent N'_i.
REQUEST_SETS = ("selection", "candidates")
# Which agents of a team step enter the minibatch: "needed" = those that decide
# and whom they hear (samples.needed_rows), "all" = every agent.
BATCH_AGENTS = ("needed", "all")
AUGMENT = ("none", "symmetries")
# Settings of keys that runs made before the key existed were trained with:
# a run.json without the key is read with this value, so those runs resume.
LEGACY_DEFAULTS = {"batch_agents": "all", "augment": "none", "request_sets": "selection",
                   "skip_loss_weight": 0.0, "selection_loss_weight": 0.0,
                   "selection_positive_share": 0.9}
# Which solved validation cases a run validates on: "first" = the first
# validation.cases of them (runs made before 2026-12-18's change: on the paper
# data, two of its 75 validation maps), "spread" = as many spread evenly over
# all of them (so over every map).  New runs take the last; run.json records it.
VALIDATION_PICKS = ("first", "spread")


def resolve_variant(name: str) -> str:
    """Check that training ``name`` produces its own weights (not GAT-GS-noS); return it."""
    try:
        v = load_variant(name)
    except KeyError as err:
        raise TrainingError(str(err).strip("'\"")) from None
    if v.weights != name:
        raise TrainingError(f"variant {name} uses the weights of {v.weights}; train "
                            f"--variant {v.weights}")
    return name


# -- data -------------------------------------------------------------------------

class TrainingData:
    """Training trajectories (dataset + online-expert additions) as samples of one variant.

    ``workers`` > 1 builds the dataset's samples map by map in that many
    processes (the result is the same, in the same order).
    """

    def __init__(self, data_dir, variant: str, progress: bool = False, workers: int = 1):
        self.variant = training_variant(variant)
        self.policy = selection_policy(self.variant)
        self.samples = SampleSet(self.variant.selection == COUNTERFACTUAL)
        self.gmaps: Dict[int, Any] = {}
        self.distances: Dict[int, DistanceCache] = {}
        self.train_cases: List[ExpertCase] = []
        self.val_cases: List[ExpertCase] = []
        self.trajectories = 0
        from tqdm import tqdm  # noqa: PLC0415

        jobs = []
        for shard in ds.iter_shards(data_dir):
            if shard.split not in ("train", "validation"):
                continue
            self.gmaps[shard.index] = shard.gmap
            trajectories = []
            for k in shard.solved():
                ec = ExpertCase(shard.index, shard.case(k), shard.expert_paths(k),
                                shard.expert_actions(k))
                if shard.split == "validation":
                    self.val_cases.append(ec)
                    continue
                self.train_cases.append(ec)
                trajectories.append(Trajectory(shard.index, shard.goals[k], ec.paths,
                                               ec.actions, "expert"))
            if trajectories:
                jobs.append((variant, shard.gmap, trajectories))
        if not self.train_cases:
            raise TrainingError(f"{data_dir} has no solved training case")
        bar = tqdm(total=len(jobs), desc="samples", unit="map", disable=not progress)
        if workers > 1 and len(jobs) > 1:
            spawn = multiprocessing.get_context("spawn")  # no fork of a process holding torch
            with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=spawn) as pool:
                for (_, _, trajectories), samples in zip(jobs, pool.map(_map_samples, jobs)):
                    self.samples.extend(samples)
                    self.trajectories += len(trajectories)
                    bar.update()
        else:
            for _, _, trajectories in jobs:
                for traj in trajectories:
                    self.add(traj)
                bar.update()
        bar.close()

    def distance_cache(self, key: int) -> DistanceCache:
        """Return the BFS cache of map ``key`` (shared by samples and rollouts)."""
        if key not in self.distances:
            self.distances[key] = DistanceCache(self.gmaps[key])
        return self.distances[key]

    def add(self, traj: Trajectory) -> None:
        """Turn one trajectory into team-step samples."""
        add_trajectory(self.samples, self.policy, self.gmaps[traj.map_key],
                       traj.goals.tolist(), traj.paths, traj.actions,
                       self.distance_cache(traj.map_key))
        self.trajectories += 1


# Below this many expert team steps one process builds the samples faster than
# starting workers (each imports torch, a few seconds).
POOL_MIN_TEAM_STEPS = 20000


def _sample_workers(cfg: Dict[str, Any], summary: Dict[str, Any]) -> int:
    """Return how many processes build the samples: ``workers``, 1 for small data."""
    if int(summary.get("train", {}).get("team_steps", 0)) < POOL_MIN_TEAM_STEPS:
        return 1
    return int(cfg["workers"] or os.cpu_count() or 1)


def _map_samples(job) -> SampleSet:
    """Build the samples of one map's expert trajectories (a worker of TrainingData)."""
    variant, gmap, trajectories = job
    v = training_variant(variant)
    samples = SampleSet(v.selection == COUNTERFACTUAL)
    policy, distances = selection_policy(v), DistanceCache(gmap)
    for traj in trajectories:
        add_trajectory(samples, policy, gmap, traj.goals.tolist(), traj.paths, traj.actions,
                       distances)
    return samples


# -- the run ----------------------------------------------------------------------

def _warm_start(path, variant: str):
    """Read the checkpoint a run starts from; returns ``(net, sha256 of the file)``.

    Its architecture must be ``variant``'s (a GAT-G checkpoint can start a
    GAT-GS run: same net, other communication).  The hash goes into
    ``run.json`` so a resume cannot silently switch the starting point.
    """
    try:
        net, _ = load_checkpoint(path, variant)
    except CheckpointError as err:
        raise TrainingError(f"--init-from: {err}") from None
    return net, file_sha256(path)


def _inference_policy(net, variant) -> Policy:
    """Wrap a frozen CPU copy of ``net`` as a simulator policy (the training net is untouched)."""
    return Policy(copy.deepcopy(net).cpu().eval(), variant)


def _better(new: Dict[str, Any], old: Optional[Dict[str, Any]]) -> bool:
    if old is None:
        return True
    if new["success"] != old["success"]:
        return new["success"] > old["success"]
    fv_new = new["flowtime_variation"]
    fv_old = old["flowtime_variation"]
    return fv_new is not None and (fv_old is None or fv_new < fv_old)


def _identity_config(cfg: Dict[str, Any]) -> Dict[str, Any]:
    """Return what of the config makes a run what it is (run.json).

    Run length, threads, workers, device, progress and the warm-start path do
    not (its hash goes in instead); a rollout ``shield`` left at ``idle`` is
    left out, so runs
    from before that key existed still resume (as do runs without the keys
    of :data:`LEGACY_DEFAULTS`, see :func:`_open_run`).
    """
    out = {k: v for k, v in cfg.items()
           if k not in ("epochs", "threads", "workers", "device", "time_budget_min",
                        "progress", "init_from")}
    for section in ("online_expert", "validation"):
        if isinstance(out.get(section), dict) and out[section].get("shield") == IDLE:
            out[section] = {k: v for k, v in out[section].items() if k != "shield"}
    return out


def train(variant: str, data_dir, out_dir, cfg: Dict[str, Any], sim: SimSettings,
          resume: bool = False, log=print) -> Dict[str, Any]:
    """Train ``variant`` on ``data_dir`` into ``out_dir``; return the final status.

    ``cfg`` is the resolved ``train:`` section (:func:`gatgs_ros.settings.train_config`),
    ``sim`` the settings of the validation and online-expert rollouts.

    ``resume`` continues a run from its ``state.pt`` (the same command line);
    without it, a folder that already holds a run is an error.  Stops after
    ``epochs`` or once ``time_budget_min`` has passed (state saved: rerun with
    ``resume`` to go on).
    """
    began = time.perf_counter()
    variant = resolve_variant(variant)
    cfg = _checked_config(variant, cfg)
    torch.set_num_threads(int(cfg["threads"]))
    device = training_device(cfg["device"])
    out = Path(out_dir)
    files = {k: out / v for k, v in cfg["files"].items()}
    init_net, pick = _open_run(out, variant, cfg, data_dir, resume)
    progress = bool(cfg["progress"])
    summary = ds.summarize(data_dir)
    data = TrainingData(data_dir, variant, progress, _sample_workers(cfg, summary))
    net, opt, sched = _optimiser(data.variant, cfg, init_net, device)
    epoch, best, added = 0, None, []
    if resume and files["state"].is_file():
        epoch, best, added = run_files.restore(files, net, opt, sched)
        for traj in added:
            data.add(traj)
        log(f"resumed {out} at epoch {epoch} ({len(added)} online-expert trajectories)")
    rows = run_files.read_log(files["log_csv"], epoch)
    seed = int(cfg["seed"])
    status = "finished"
    while epoch < int(cfg["epochs"]):
        t0 = time.perf_counter()
        epoch += 1
        order = np.random.default_rng([seed, epoch]).permutation(len(data.samples))
        turns = None
        if cfg["augment"] == "symmetries":
            turns = np.random.default_rng([seed, epoch, 2]).choice(
                symmetry.allowed(tuple(data.variant.fov)), len(order))
        loss, accuracy = run_epoch(net, opt, data.samples, order, cfg,
                                   desc=f"epoch {epoch}", progress=progress, turns=turns)
        lr = opt.param_groups[0]["lr"]
        sched.step()
        row = {"epoch": epoch, "lr": lr, "loss": loss, "accuracy": accuracy,
               "team_steps": len(data.samples), "decisions": data.samples.decisions(),
               "trajectories": data.trajectories}
        budget = cfg.get("time_budget_min")
        out_of_time = (budget is not None
                       and time.perf_counter() - began > 60.0 * float(budget))
        check = epoch % int(cfg["online_expert"]["every_epochs"]) == 0
        if check or epoch == int(cfg["epochs"]) or out_of_time:
            # The online expert runs every C epochs only (so a run stopped and
            # resumed trains exactly like one that never stopped); the last
            # epoch, and one that stops for the time budget, is validated in
            # any case (so best.pt exists).
            report, metrics = _check_and_validate(net, data, variant, cfg, sim, epoch, check,
                                                  pick)
            added.extend(report.added)
            row.update(added_failed=report.failed - report.unsolved,
                       added_deviated=report.deviated, online_unsolved=report.unsolved,
                       val_success=metrics["success"],
                       val_flowtime_variation=metrics["flowtime_variation"])
            if _better(metrics, best):
                best = metrics
                save_checkpoint(files["best"], net, load_variant(variant),
                                _meta(cfg, summary, metrics, epoch, variant, data))
            log(f"epoch {epoch}: online expert {report.to_dict()}, validation "
                f"{metrics['success']:.3f} success, f_v {metrics['flowtime_variation']}")
        row["epoch_s"] = round(time.perf_counter() - t0, 2)
        row["elapsed_s"] = round(time.perf_counter() - began, 1)
        rows.append(row)
        save_checkpoint(files["last"], net, load_variant(variant),
                        _meta(cfg, summary, best, epoch, variant, data))
        run_files.save_state(files, net, opt, sched, epoch, best, added)
        run_files.write_log(files["log_csv"], rows)
        run_files.plot_log(rows, files["log_png"], f"{variant} ({cfg['preset']})")
        log(f"epoch {epoch}: loss {row['loss']:.4f}, accuracy {row['accuracy']:.3f}, "
            f"{row['team_steps']} team steps, {row['epoch_s']} s")
        if out_of_time and epoch < int(cfg["epochs"]):
            status = "time_budget"
            break
    return {"status": status, "epoch": epoch, "best": best, "out": str(out),
            "team_steps": len(data.samples), "trajectories": data.trajectories}


def _checked_config(variant: str, cfg: Dict[str, Any]) -> Dict[str, Any]:
    """Reject the combinations of the run's config that cannot train; return it."""
    for key, choices in (("request_sets", REQUEST_SETS), ("augment", AUGMENT),
                         ("batch_agents", BATCH_AGENTS)):
        if cfg[key] not in choices:
            raise TrainingError(f"{key} must be one of {', '.join(choices)}, "
                                f"got {cfg[key]!r}")
    v = load_variant(variant)
    for key in ("skip_loss_weight", "selection_loss_weight"):
        if float(cfg[key]) and v.aggregator != GAT:
            raise TrainingError(f"{key} needs a GAT variant (the MLP of {variant} "
                                "does not take the CNN feature alone)")
    if not 0.0 < float(cfg["selection_positive_share"]) < 1.0:
        raise TrainingError("selection_positive_share must lie between 0 and 1, got "
                            f"{cfg['selection_positive_share']}")
    if float(cfg["selection_loss_weight"]) and not (
            v.selection == COUNTERFACTUAL and cfg["request_sets"] == "candidates"):
        raise TrainingError("selection_loss_weight needs a variant with the request-reply "
                            "selection (gat_gs, gat_s) and request_sets: candidates (its "
                            "targets say which candidates change the action of the net "
                            "that hears them all)")
    return cfg


def _open_run(out: Path, variant: str, cfg: Dict[str, Any], data_dir, resume: bool):
    """Check ``out`` against the run asked for and write its ``run.json``.

    Returns the warm-start net (``None`` without ``init_from``) and the run's
    :data:`VALIDATION_PICKS` entry (a run keeps the one it started with).
    """
    identity = {"variant": variant, "dataset": ds.identity_of(data_dir),
                "solutions_sha256": ds.solutions_digest(data_dir),
                "config": _identity_config(cfg), "validation_pick": VALIDATION_PICKS[-1]}
    init_net = None
    if cfg.get("init_from"):
        init_net, init_sha = _warm_start(cfg["init_from"], variant)
        identity["init_from_sha256"] = init_sha  # the file, wherever it lies
    run_file = out / "run.json"
    if run_file.is_file():
        try:
            old = json.loads(run_file.read_text())
        except (OSError, ValueError) as err:
            raise TrainingError(f"{run_file} is unreadable ({err}); this run cannot be "
                                "continued") from None
        if not resume:
            raise TrainingError(f"{out} already holds a run; pass --resume to continue it "
                                "or choose another --out")
        if isinstance(old.get("config"), dict):
            old["config"] = {**LEGACY_DEFAULTS, **old["config"]}
        # Runs from before the digest resume on what they find (and record it).
        old.setdefault("solutions_sha256", identity["solutions_sha256"])
        identity["validation_pick"] = old.setdefault("validation_pick", VALIDATION_PICKS[0])
        if old["solutions_sha256"] != identity["solutions_sha256"]:
            raise TrainingError(
                f"the expert solutions in {data_dir} are not those {out} trained on "
                "(regenerated with other ECBS limits, or a solve the wall-clock limit "
                "ended on one machine only), so the run would not continue as it "
                "started; regenerate the dataset with the same limits, or start a new "
                "run")
        if old != identity:
            differ = ", ".join(_differ(old, identity))
            raise TrainingError(f"{out} holds another training ({differ} differ); "
                                "resume with the same command")
    elif resume:
        raise TrainingError(f"nothing to resume in {out} (no {run_file.name}); "
                            "leave out --resume to start a run there")
    out.mkdir(parents=True, exist_ok=True)
    run_file.write_text(json.dumps(identity, indent=2, sort_keys=True) + "\n")
    return init_net, identity["validation_pick"]


def training_device(name: str) -> torch.device:
    """Return the torch device ``name`` (``cpu``, ``cuda``, ``cuda:1``) if it is here."""
    try:
        device = torch.device(name)
    except RuntimeError:
        raise TrainingError(f"device must be cpu or cuda[:N], got {name!r}") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise TrainingError(f"device {name}: no CUDA device here (torch {torch.__version__}"
                            f"{'' if torch.version.cuda else ', built without CUDA'})")
    if device.type not in ("cpu", "cuda"):
        raise TrainingError(f"device must be cpu or cuda[:N], got {name!r}")
    return device


def _differ(old: Dict[str, Any], new: Dict[str, Any], prefix: str = "") -> List[str]:
    """Dotted names of the keys whose values differ between two run identities."""
    out = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _differ(a, b, f"{prefix}{key}.")
        elif a != b:
            out.append(prefix + key)
    return out


def _optimiser(variant, cfg: Dict[str, Any], init_net=None, device=None):
    """Return the fresh ``(net, Adam, MultiStepLR)`` of a run, the net on ``device``.

    The weights are drawn on the CPU, so a run starts the same on any device.
    """
    net = build_net(variant.architecture(), int(cfg["seed"]))
    if init_net is not None:
        net.load_state_dict(init_net.state_dict())
    net.to(device or "cpu")
    opt = torch.optim.Adam(net.parameters(), lr=float(cfg["lr"]),
                           betas=tuple(float(b) for b in cfg["betas"]), fused=True)
    sched = torch.optim.lr_scheduler.MultiStepLR(
        opt, [int(m) for m in cfg["lr_milestones"]], float(cfg["lr_gamma"]))
    return net, opt, sched


def run_epoch(net, opt, samples: SampleSet, order: np.ndarray, cfg: Dict[str, Any],
              timer: StageTimer = None, desc: str = "epoch", progress: bool = False,
              turns: Optional[np.ndarray] = None):
    """One pass over ``samples`` in ``order`` (minibatches of team steps).

    Returns ``(loss, accuracy)`` over the deciding agents; the logged loss is
    the paper's (Eq. 11), the skip term only trains.  ``turns[q]``: the grid
    symmetry of team step ``order[q]`` (augmentation; default none).
    ``timer`` receives the time of every stage (the training benchmark reads it).
    """
    from tqdm import tqdm  # noqa: PLC0415

    timer = timer or StageTimer(enabled=False)
    bsz = int(cfg["batch_team_steps"])
    skip_weight = float(cfg["skip_loss_weight"])
    selection_weight = float(cfg["selection_loss_weight"])
    select = cfg["request_sets"] == "selection"
    needed_only = cfg["batch_agents"] == "needed"
    device = next(net.parameters()).device
    net.train()
    total, right, seen = 0.0, 0, 0
    for at in tqdm(range(0, len(order), bsz), desc=desc, unit="batch",
                   disable=not progress, leave=False):
        batch = make_batch(samples, order[at:at + bsz], net, select, timer, needed_only,
                           None if turns is None else turns[at:at + bsz],
                           counterfactuals=bool(selection_weight))
        batch = batch.to(device)
        keep = batch.decide
        if not bool(keep.any()):
            continue
        with timer("cnn"):
            if selection_weight:
                feats, cf_feats = net.cnn(torch.cat([batch.obs, batch.cf_obs])).split(
                    [len(batch.obs), len(batch.cf_obs)])
            else:
                feats = net.cnn(batch.obs)
        with timer("aggregation_mlp"):
            logits = net.aggregate_logits(feats, batch.neighbours)
            loss = objective = F.cross_entropy(logits[keep], batch.target[keep])
            if skip_weight:
                objective = objective + skip_weight * F.cross_entropy(
                    net.skip_logits(feats)[keep], batch.target[keep])
            if selection_weight and len(batch.cf_obs):
                objective = objective + selection_weight * selection_loss(
                    net, feats, cf_feats, logits, batch,
                    float(cfg["selection_positive_share"]))
        with timer("backward"):
            opt.zero_grad()
            objective.backward()
        with timer("optimizer"):
            opt.step()
        n = int(keep.sum())
        total += loss.item() * n
        seen += n
        right += int((logits[keep].argmax(1) == batch.target[keep]).sum())
    return total / max(seen, 1), right / max(seen, 1)


def selection_targets(net, feats: torch.Tensor, logits: torch.Tensor, batch) -> torch.Tensor:
    """Whether hearing candidate ``j`` changes agent ``i``'s action, per counterfactual row.

    Compares the arg-max of ``logits`` (``i`` hears every candidate) with that of
    the same net when ``i`` hears every candidate but ``j``: the question the
    temporary actions of section 4.4.1 answer at inference without ``j``'s feature.
    """
    with torch.no_grad():
        owner = batch.cf_owner
        neigh = batch.neighbours[owner]
        f = feats.detach()
        but_j = neigh >= 0
        but_j[torch.arange(len(owner)), batch.cf_slot] = False
        without = net.mlp(net.aggregator.on_graph(f, neigh.clamp(min=0), but_j, owner))
        return without.argmax(1) != logits.detach()[owner].argmax(1)


def selection_loss(net, feats: torch.Tensor, cf_feats: torch.Tensor, logits: torch.Tensor,
                   batch, positive_share: float) -> torch.Tensor:
    """Train the temporary actions to differ exactly for the candidates that matter.

    The probability that the temporary actions of ``o_i`` and ``o_{i,-j}``
    agree (both drawn from their softmax) is a classifier of "``j`` does not
    matter"; its binary cross-entropy with :func:`selection_targets` moves the
    arg-max test of Eq. 2 toward the candidates whose feature changes the action.
    Few candidates matter (~4% on the 20x20/10 data), and missing one costs
    more than one request too many, so the mean over those that matter carries
    ``positive_share`` of the loss and the mean over the rest the remainder.
    """
    matters = selection_targets(net, feats, logits, batch)
    own = torch.softmax(net.skip_logits(feats[batch.cf_owner]), 1)
    without = torch.softmax(net.skip_logits(cf_feats), 1)
    agree = (own * without).sum(1).clamp(1e-6, 1 - 1e-6)
    terms = F.binary_cross_entropy(agree, (~matters).float(), reduction="none")
    parts = ((matters, positive_share), (~matters, 1.0 - positive_share))
    return sum(w * terms[part].mean() for part, w in parts if bool(part.any()))


def validation_cases(cases: Sequence, n: int, pick: str) -> list:
    """Return the ``n`` of ``cases`` a run validates on (:data:`VALIDATION_PICKS`)."""
    if pick == "first" or n >= len(cases):
        return list(cases[:n])
    return [cases[int(k)] for k in np.linspace(0, len(cases) - 1, n).round()]


def _check_and_validate(net, data: TrainingData, variant: str, cfg: Dict[str, Any],
                        sim: SimSettings,
                        epoch: int, check: bool, pick: str):
    """Run the online expert (when ``check``) and the validation of ``epoch``.

    Returns ``(report, metrics)``; the report's trajectories are already in ``data``.
    """
    oe, vcfg = cfg["online_expert"], cfg["validation"]
    progress = bool(cfg["progress"])
    report = Report()
    if check:
        picks = np.random.default_rng([int(cfg["seed"]), epoch, 1]).choice(
            len(data.train_cases), min(int(oe["cases"]), len(data.train_cases)),
            replace=False)
        report = run_check(_inference_policy(net, data.variant),
                           [data.train_cases[int(k)] for k in picks], oe, sim,
                           data.distances, progress)
        for traj in report.added:
            data.add(traj)
    val_variant = load_variant(variant) if vcfg["strategy_switch"] else data.variant
    metrics = validate(_inference_policy(net, val_variant),
                       validation_cases(data.val_cases, int(vcfg["cases"]), pick),
                       sim, data.distances, progress,
                       vcfg.get("shield", IDLE))
    metrics["epoch"] = epoch
    return report, metrics


def dataset_loss(net, samples: SampleSet, batch_team_steps: int, skip: bool = False) -> float:
    """Mean cross-entropy over every deciding agent of ``samples``, net in eval mode.

    ``skip``: of the MLP on the CNN feature alone (the aggregation skipped).
    """
    was = net.training
    net.eval()
    total, seen = 0.0, 0
    with torch.no_grad():
        for at in range(0, len(samples), batch_team_steps):
            steps = np.arange(at, min(at + batch_team_steps, len(samples)))
            batch = make_batch(samples, steps, net)
            keep = batch.decide
            if bool(keep.any()):
                logits = (net.skip_logits(net.cnn(batch.obs)) if skip
                          else net(batch.obs, batch.neighbours))[keep]
                total += F.cross_entropy(logits, batch.target[keep], reduction="sum").item()
                seen += int(keep.sum())
    net.train(was)
    return total / max(seen, 1)


def _meta(cfg, summary, metrics, epoch, variant, data) -> Dict[str, Any]:
    return {"training": {k: v for k, v in cfg.items() if k != "files"},
            "trained_variant": variant, "epoch": epoch,
            "dataset": {"summary": summary, "team_steps": len(data.samples),
                        "trajectories": data.trajectories},
            "validation": metrics}
