"""The files of one training run folder that a resume reads back, written atomically.

``state.pt`` (model, optimiser, scheduler, RNG states, epoch, best), the
online expert's ``additions.npz`` and the ``log.csv``/``log.png`` of every
epoch (see :mod:`gatgs_ros.training.train` for the folder layout).  Each file
is written to a temporary name and renamed, so a run stopped at any moment
resumes from a consistent folder.
"""

from __future__ import annotations

import csv
import os
import random
from pathlib import Path
from typing import Any, Dict, List

import numpy as np
import torch

from . import dataset as ds
from .online_expert import Trajectory


class TrainingError(ValueError):
    """Bad training input: unknown variant, a run folder of another training, ..."""


LOG_FIELDS = ("epoch", "lr", "loss", "accuracy", "team_steps", "decisions",
              "trajectories", "added_failed", "added_deviated", "online_unsolved",
              "val_success", "val_flowtime_variation", "epoch_s", "elapsed_s")


def save_additions(path: Path, added: List[Trajectory]) -> None:
    """Write the online-expert trajectories (concatenated along time, with lengths)."""
    arrays = {"map_key": np.array([t.map_key for t in added], dtype=np.int64),
              "why": np.array([t.why for t in added], dtype="U16"),
              "steps": np.array([t.actions.shape[0] for t in added], dtype=np.int64)}
    if added:
        arrays["goals"] = np.stack([t.goals for t in added]).astype(np.int16)
        arrays["paths"] = np.concatenate([t.paths for t in added]).astype(np.int16)
        arrays["actions"] = np.concatenate([t.actions for t in added]).astype(np.uint8)
    ds.write_npz(path, arrays)


def load_additions(path: Path) -> List[Trajectory]:
    """Read :func:`save_additions`' file (missing file: none)."""
    if not path.is_file():
        return []
    out = []
    with np.load(path) as z:
        p = a = 0
        for k, steps in enumerate(z["steps"].tolist()):
            out.append(Trajectory(int(z["map_key"][k]), z["goals"][k],
                                  z["paths"][p:p + steps + 1], z["actions"][a:a + steps],
                                  str(z["why"][k])))
            p += steps + 1
            a += steps
    return out


def atomic_save(obj, path: Path) -> None:
    """``torch.save`` to a temporary name, then rename."""
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def rng_state() -> Dict[str, Any]:
    """Return the torch, numpy and Python RNG states (what ``state.pt`` keeps)."""
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state()[1].tolist(),
            "python": list(random.getstate()[1])}


def set_rng_state(state: Dict[str, Any]) -> None:
    """Restore :func:`rng_state`'s states."""
    torch.set_rng_state(state["torch"])
    np.random.set_state(("MT19937", np.asarray(state["numpy"], dtype=np.uint32), 624, 0, 0.0))
    random.setstate((3, tuple(state["python"]), None))


def restore(files: Dict[str, Path], net, opt, sched):
    """Load ``state.pt`` (and its ``additions.npz``) into the run; ``(epoch, best, added)``.

    Any unreadable or foreign file is one :class:`TrainingError` naming it.
    """
    path = files["state"]
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
        net.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        set_rng_state(state["rng"])
        epoch, best, count = int(state["epoch"]), state["best"], int(state["additions"])
    except Exception as err:  # noqa: BLE001 - whatever breaks, the file is corrupt
        raise TrainingError(f"cannot resume from {path}: corrupt or not this run's "
                            f"state ({type(err).__name__}: {err})") from None
    path = files["additions"]
    try:
        added = load_additions(path)[:count]
    except Exception as err:  # noqa: BLE001
        raise TrainingError(f"cannot resume from {path}: corrupt ({type(err).__name__}: "
                            f"{err})") from None
    return epoch, best, added


def read_log(path: Path, upto: int) -> List[Dict[str, str]]:
    """Return the rows of ``log.csv`` up to epoch ``upto`` (none without the file)."""
    if not path.is_file():
        return []
    with path.open() as fh:
        return [r for r in csv.DictReader(fh) if int(r["epoch"]) <= upto]


def write_log(path: Path, rows: List[Dict[str, Any]]) -> None:
    """Write ``log.csv`` (columns :data:`LOG_FIELDS`)."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, LOG_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in LOG_FIELDS})
    os.replace(tmp, path)


def plot_log(rows: List[Dict[str, Any]], path: Path, title: str) -> None:
    """Loss, validation success and dataset size per epoch as a PNG (matplotlib Agg)."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    ep = [int(r["epoch"]) for r in rows]
    fig, axes = plt.subplots(3, 1, figsize=(6, 7), sharex=True)
    axes[0].plot(ep, [float(r["loss"]) for r in rows])
    axes[0].set_ylabel("loss")
    val = [(int(r["epoch"]), float(r["val_success"])) for r in rows
           if r.get("val_success") not in ("", None)]
    if val:
        axes[1].plot(*zip(*val), marker="o")
    axes[1].set_ylabel("val success")
    axes[1].set_ylim(0, 1)
    axes[2].plot(ep, [int(r["team_steps"]) for r in rows])
    axes[2].set_ylabel("team steps")
    axes[2].set_xlabel("epoch")
    fig.suptitle(title)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    os.replace(tmp, path)


def save_state(files: Dict[str, Path], net, opt, sched, epoch: int, best, added) -> None:
    """Write what a resume needs (``state.pt`` last, so it never points past the rest)."""
    save_additions(files["additions"], added)
    atomic_save({"model": net.state_dict(), "optimizer": opt.state_dict(),
                 "scheduler": sched.state_dict(), "rng": rng_state(),
                 "epoch": epoch, "best": best, "additions": len(added)},
                files["state"])
