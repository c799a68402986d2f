"""Expert datasets (paper sections 4.6, 5.1): random maps and cases solved by ECBS.

**Layout** of a dataset folder::

    DIR/dataset.json        what was asked (preset, sizes, seed, split): reruns must match
    DIR/maps/map_00017.npz  one shard per map (numpy, compressed), written atomically
    DIR/summary.json        counts per split, unsolved cases by reason (after a run)

A shard holds, for its ``C`` cases of ``M`` agents (``T`` = the longest
expert makespan of the map):

=============  =======================  =========================================
``grid``       ``uint8 [H, W]``         the map (1 = obstacle)
``map_index``  ``int64 []``             index of the map in the dataset
``split``      ``str []``               ``train`` / ``validation`` / ``test``
``starts``     ``int16 [C, M, 2]``      start cells ``(row, col)``
``goals``      ``int16 [C, M, 2]``      goal cells
``status``     ``U16 [C]``              ECBS reason: ``solved``, ``time_limit``, ...
``steps``      ``int16 [C]``            expert makespan (0 when unsolved)
``paths``      ``int16 [C, T + 1, M, 2]`` expert cells, padded with the last cell
``actions``    ``uint8 [C, T, M]``      expert actions (``gatgs_ros.core.grid`` ids)
=============  =======================  =========================================

Observations are **not** stored: they are rebuilt at training time from the
map, the cells and the goals by :mod:`gatgs_ros.policy.observation`, the one
implementation the simulator and the robots use, so a dataset serves every
variant (path channel or not) and stays ~1 kB per case.

**Determinism.**  Map ``k`` and its cases are drawn from
``numpy.random.default_rng([seed, k])``; the split permutes the map indexes
with ``default_rng(seed)``.  The worker count therefore changes nothing.
ECBS stops at ``expert_node_limit`` high-level nodes, a count, so which cases are
solved does not depend on the machine either; the wall-clock limit
(``expert_time_limit_s``) is only a safety net far above it (a solve it ends is
recorded as ``time_limit`` in the summary).  A training run records
:func:`solutions_digest` and refuses to resume on other solutions.

**Resuming.**  A map whose shard exists is not solved again; an interrupted
run redoes at most the maps that were in flight.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Dict, Iterator, List, Optional, Sequence

import numpy as np

from gatgs_ros.core.cases import Case, draw_distinct_cases, random_case, random_map
from gatgs_ros.core.ecbs import SearchLimits, solve_ecbs
from gatgs_ros.core.grid import GridMap, action_between
from gatgs_ros.core.metrics import pad_paths
from gatgs_ros.presets import get_preset

SPLITS = ("train", "validation", "test")
SOLVED = "solved"
CONFIG_FILE, SUMMARY_FILE, MAPS_DIR = "dataset.json", "summary.json", "maps"
SHARD_FORMAT = "map_{index:05d}.npz"


class DatasetError(ValueError):
    """A dataset folder that is missing, corrupt, or made with other settings."""


def identity(cfg: Dict[str, Any]) -> Dict[str, Any]:
    """Return what makes two datasets the same (compared on resume)."""
    p = get_preset(cfg["case_preset"])
    return {"case_preset": p.name, "height": p.height, "width": p.width,
            "num_agents": p.num_agents, "density": p.density, "seed": int(cfg["seed"]),
            "maps": int(cfg["maps"]), "cases_per_map": int(cfg["cases_per_map"]),
            "split": {k: float(cfg["split"][k]) for k in SPLITS}}


def split_of_maps(maps: int, split: Dict[str, float], seed: int) -> List[str]:
    """Return the split of every map index: a seeded permutation cut by the fractions."""
    total = sum(float(split[k]) for k in SPLITS)
    n_train = int(round(maps * float(split["train"]) / total))
    n_val = int(round(maps * float(split["validation"]) / total))
    if maps >= len(SPLITS):
        n_train = min(max(n_train, 1), maps - 2)
        n_val = min(max(n_val, 1), maps - n_train - 1)
    out = [""] * maps
    for rank, k in enumerate(np.random.default_rng(seed).permutation(maps)):
        out[int(k)] = ("train" if rank < n_train else
                       "validation" if rank < n_train + n_val else "test")
    return out


def draw_map_cases(ident: Dict[str, Any], index: int) -> List[Case]:
    """Map ``index`` of the dataset and its distinct cases (core drawing functions)."""
    preset = get_preset(ident["case_preset"])
    rng = np.random.default_rng([int(ident["seed"]), int(index)])
    gmap = random_map(preset.height, preset.width, preset.density, rng)
    return draw_distinct_cases(
        lambda kept: random_case(gmap, preset.num_agents, rng,
                                 name=f"map{index:05d}_case{kept:03d}"),
        int(ident["cases_per_map"]), preset.draws_per_case)


def expert_actions(paths: Sequence[Sequence]) -> np.ndarray:
    """``uint8 [T, M]`` actions that move each agent along its (padded) path."""
    padded = pad_paths(paths)
    steps = len(padded[0]) - 1
    out = np.zeros((steps, len(padded)), dtype=np.uint8)
    for i, path in enumerate(padded):
        for t in range(steps):
            out[t, i] = action_between(path[t], path[t + 1])
    return out


def solve_case(case: Case, limits: SearchLimits):
    """ECBS on ``case``: ``(reason, padded paths [T + 1][M] or None)``."""
    res = solve_ecbs(case.gmap, case.starts, case.goals, limits)
    if not res.success:
        return res.reason, None
    return SOLVED, pad_paths(res.paths)


def _pack(index: int, split: str, gmap: GridMap, cases: Sequence[Case],
          solutions: Sequence) -> Dict[str, np.ndarray]:
    c, m = len(cases), cases[0].num_agents if cases else 0
    longest = max((len(p[0]) - 1 for _, p in solutions if p is not None), default=0)
    paths = np.zeros((c, longest + 1, m, 2), dtype=np.int16)
    actions = np.zeros((c, longest, m), dtype=np.uint8)
    steps = np.zeros(c, dtype=np.int16)
    for k, (case, (_, padded)) in enumerate(zip(cases, solutions)):
        if padded is None:
            continue
        full = pad_paths(padded, longest + 1)
        paths[k] = np.asarray(full, dtype=np.int16).transpose(1, 0, 2)
        actions[k] = expert_actions(full)
        steps[k] = len(padded[0]) - 1
    return {"grid": gmap.grid.astype(np.uint8), "map_index": np.int64(index),
            "split": np.array(split),
            "starts": np.array([c.starts for c in cases], dtype=np.int16).reshape(c, m, 2),
            "goals": np.array([c.goals for c in cases], dtype=np.int16).reshape(c, m, 2),
            "status": np.array([r for r, _ in solutions], dtype="U16"),
            "steps": steps, "paths": paths, "actions": actions}


def write_npz(path: Path, arrays: Dict[str, np.ndarray]) -> None:
    """Write a compressed ``.npz`` atomically (temp file, then rename)."""
    tmp = path.with_name(path.name + f".tmp{os.getpid()}.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def _solve_map(job) -> Dict[str, Any]:
    """Worker: draw, solve and write one map; returns its per-status counts."""
    root, ident, index, split, limits = job
    cases = draw_map_cases(ident, index)
    solutions = [solve_case(c, limits) for c in cases]
    gmap = cases[0].gmap if cases else GridMap(np.zeros((1, 1), np.uint8))
    write_npz(Path(root) / MAPS_DIR / SHARD_FORMAT.format(index=index),
              _pack(index, split, gmap, cases, solutions))
    return {"index": index, "split": split, "status": [r for r, _ in solutions]}


def _read_json(path: Path) -> Optional[dict]:
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise DatasetError(f"cannot read {path}: {err}") from None


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)


def _shard_ok(path: Path) -> bool:
    try:
        with np.load(path) as z:
            return {"status", "paths", "actions"} <= set(z.files)
    except Exception:  # noqa: BLE001 - any unreadable shard is redone
        return False


def generate(root, cfg: Dict[str, Any], expert: SearchLimits, workers: Optional[int] = None,
             progress: Optional[bool] = None) -> Dict[str, Any]:
    """Generate (or finish) the dataset ``cfg`` in folder ``root``; return the summary.

    ``expert`` is ``config/expert.yaml``'s ECBS; the dataset's own
    ``expert_time_limit_s`` and ``expert_node_limit`` (when set) replace its limits.

    ``workers`` = 1 solves in this process (the tests rely on that to count
    solves); more use a process pool.  Raises :class:`DatasetError` when
    ``root`` holds a dataset made with other settings.
    """
    root = Path(root)
    ident = identity(cfg)
    (root / MAPS_DIR).mkdir(parents=True, exist_ok=True)
    old = _read_json(root / CONFIG_FILE)
    if old is not None and old != ident:
        diff = sorted(k for k in set(old) | set(ident) if old.get(k) != ident.get(k))
        raise DatasetError(f"{root} holds a dataset made with other settings "
                           f"({', '.join(diff)} differ); use another folder")
    _write_json(root / CONFIG_FILE, ident)
    splits = split_of_maps(ident["maps"], ident["split"], ident["seed"])
    todo = [k for k in range(ident["maps"])
            if not _shard_ok(root / MAPS_DIR / SHARD_FORMAT.format(index=k))]
    limits = expert.within(float(cfg["expert_time_limit_s"]))
    if cfg.get("expert_node_limit") is not None:
        limits = replace(limits, node_limit=int(cfg["expert_node_limit"]))
    jobs = [(str(root), ident, k, splits[k], limits) for k in todo]
    workers = int(workers or cfg.get("workers") or os.cpu_count() or 1)
    show = cfg.get("progress", True) if progress is None else progress
    from tqdm import tqdm  # noqa: PLC0415 (only the generator needs it)

    bar = tqdm(total=len(jobs), desc="maps", unit="map", disable=not show)
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            _solve_map(job)
            bar.update()
    else:
        with get_context("spawn").Pool(workers) as pool:
            for _ in pool.imap_unordered(_solve_map, jobs):
                bar.update()
    bar.close()
    summary = summarize(root)
    summary["solved_this_run"] = len(jobs)
    summary["skipped_existing_maps"] = ident["maps"] - len(jobs)
    _write_json(root / SUMMARY_FILE, {k: v for k, v in summary.items()
                                      if k not in ("solved_this_run",
                                                   "skipped_existing_maps")})
    return summary


@dataclass
class MapShard:
    """One map's shard, loaded."""

    index: int
    split: str
    gmap: GridMap
    starts: np.ndarray
    goals: np.ndarray
    status: np.ndarray
    steps: np.ndarray
    paths: np.ndarray
    actions: np.ndarray

    def solved(self) -> List[int]:
        """Indexes of the cases ECBS solved."""
        return [k for k, s in enumerate(self.status) if s == SOLVED]

    def case(self, k: int) -> Case:
        """Case ``k`` as a :class:`~gatgs_ros.core.cases.Case`."""
        return Case(self.gmap, tuple(map(tuple, self.starts[k].tolist())),
                    tuple(map(tuple, self.goals[k].tolist())),
                    name=f"map{self.index:05d}_case{k:03d}")

    def expert_paths(self, k: int) -> np.ndarray:
        """``int16 [T_k + 1, M, 2]``: case ``k``'s expert cells up to its makespan."""
        return self.paths[k, :int(self.steps[k]) + 1]

    def expert_actions(self, k: int) -> np.ndarray:
        """``uint8 [T_k, M]``: case ``k``'s expert actions."""
        return self.actions[k, :int(self.steps[k])]


def load_shard(path) -> MapShard:
    """Read one shard; a corrupt file is a :class:`DatasetError`."""
    path = Path(path)
    try:
        with np.load(path) as z:
            return MapShard(int(z["map_index"]), str(z["split"]), GridMap(z["grid"]),
                            z["starts"], z["goals"], z["status"], z["steps"], z["paths"],
                            z["actions"])
    except (OSError, KeyError, ValueError, EOFError) as err:
        raise DatasetError(f"cannot read dataset shard {path}: {err}") from None


def identity_of(root) -> Dict[str, Any]:
    """Return the settings a dataset folder was made with (its ``dataset.json``)."""
    ident = _read_json(Path(root) / CONFIG_FILE)
    if ident is None:
        raise DatasetError(f"{root} is not a dataset folder (no {CONFIG_FILE}); "
                           "make one with `gatgs dataset`")
    return ident


def iter_shards(root, split: Optional[str] = None) -> Iterator[MapShard]:
    """Yield the shards of ``root`` in map order, optionally only those of ``split``."""
    root = Path(root)
    ident = identity_of(root)
    for k in range(int(ident["maps"])):
        path = root / MAPS_DIR / SHARD_FORMAT.format(index=k)
        if not path.is_file():
            raise DatasetError(f"{root} is incomplete: {path.name} is missing; rerun "
                               "`gatgs dataset` with the same arguments to finish it")
        shard = load_shard(path)
        if split is None or shard.split == split:
            yield shard


def solutions_digest(root, splits: Sequence[str] = ("train", "validation")) -> str:
    """Return the sha256 of the expert solutions of ``splits`` (what training reads).

    The maps and cases follow from ``dataset.json``; only the solves can differ
    between two generations of one dataset (a solve that a limit ended on one
    machine and not on another), so each shard's statuses and paths are hashed.
    """
    digest = hashlib.sha256()
    for shard in iter_shards(root):
        if shard.split in splits:
            paths = np.ascontiguousarray(shard.paths, dtype=np.int16)
            digest.update(f"{shard.index}:{shard.split}:{paths.shape}:".encode())
            digest.update("\0".join(str(s) for s in shard.status).encode())
            digest.update(paths.tobytes())
    return digest.hexdigest()


def summarize(root) -> Dict[str, Any]:
    """Count per split: maps, cases, solved, unsolved by reason, expert team steps."""
    root = Path(root)
    out: Dict[str, Any] = {"dataset": _read_json(root / CONFIG_FILE)}
    for split in SPLITS:
        counts = {"maps": 0, "cases": 0, "solved": 0, "unsolved": {}, "team_steps": 0}
        for shard in iter_shards(root, split):
            counts["maps"] += 1
            counts["cases"] += len(shard.status)
            for k, reason in enumerate(shard.status):
                if reason == SOLVED:
                    counts["solved"] += 1
                    counts["team_steps"] += int(shard.steps[k])
                else:
                    counts["unsolved"][str(reason)] = counts["unsolved"].get(str(reason), 0) + 1
        out[split] = counts
    return out
