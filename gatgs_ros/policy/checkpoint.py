"""Minimal checkpoints: a torch file holding the architecture and the weights.

Layout (a dict saved with :func:`torch.save`)::

    {"format": "gatgs_ros.policy", "version": 1,
     "variant": "gat_gs",            # the variant it was trained as
     "architecture": {...},          # VariantConfig.architecture(): sizes, aggregator
     "state_dict": {...},            # PolicyNet weights (float32)
     "meta": {...}}                  # free-form: training config, metrics, ...

Loading checks the architecture against the variant asked for, so a mismatch
is one clear :class:`CheckpointError`, not a shape traceback.  The training
issue extends ``meta``; this module stays the one reader and writer.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Dict, Optional, Tuple, Union

from gatgs_ros.config import thaw
from gatgs_ros.settings import as_variant, shipped_models_dir

from .variants import VariantConfig

FORMAT = "gatgs_ros.policy"
VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, or does not fit the requested variant."""


def file_sha256(path) -> str:
    """Return the sha256 (hex) of a file's bytes: what names a checkpoint wherever it lies."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def checkpoint_label(path) -> str:
    """Return ``sha256:<first 16 hex digits>`` of a checkpoint, as reports name models."""
    return f"sha256:{file_sha256(path)[:16]}"


def shipped_model_path(weights: str, folder=None) -> Path:
    """Return the checkpoint file of ``weights`` (a variant's ``weights`` name).

    ``<folder>/<weights>.pt``, by default in :func:`shipped_models_dir`.  The path
    may not exist (nothing trained yet): callers say what to do about it.
    """
    return (shipped_models_dir() if folder is None else Path(folder)) / f"{weights}.pt"


class ModelNotFound(CheckpointError):
    """No checkpoint file where a model was looked for."""


def resolve_model_file(variant: Union[str, VariantConfig], given=None) -> Path:
    """Return the checkpoint file of ``variant``: the one place a model path is resolved.

    ``given`` is a checkpoint file, a folder of ``<weights>.pt`` files, or ``None``
    for the shipped model (:func:`shipped_model_path`).  A file that is not there
    raises :class:`ModelNotFound` (``model file not found: PATH (variant V)``);
    callers add how their users pick another model.
    """
    v = as_variant(variant)
    path = Path(given) if given not in (None, "") else shipped_model_path(v.weights)
    if path.is_dir():
        path = shipped_model_path(v.weights, path)
    if not path.is_file():
        raise ModelNotFound(f"model file not found: {path} (variant {v.name})")
    return path


def save_checkpoint(path, net, variant: Union[str, VariantConfig],
                    meta: Optional[Dict[str, Any]] = None) -> Path:
    """Write ``net`` (trained as ``variant``) to ``path``; returns the path."""
    import torch  # noqa: PLC0415 (this module is imported by torch-free agents too)

    v = as_variant(variant)
    if net.architecture != v.architecture():
        raise CheckpointError(f"the net does not have variant {v.name!r}'s architecture")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"format": FORMAT, "version": VERSION, "variant": v.name,
                "architecture": v.architecture(),
                "state_dict": {k: t.detach().cpu() for k, t in net.state_dict().items()},
                "meta": thaw(meta or {})}, path)  # plain data: weights_only loads it
    return path


def architecture_diff(a, b, prefix="") -> str:
    """Return the first dotted key where architectures ``a`` and ``b`` differ ("" if none)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b), key=str):
            if key not in a or key not in b:
                return f"{prefix}{key}"
            found = architecture_diff(a[key], b[key], f"{prefix}{key}.")
            if found:
                return found
        return ""
    return "" if a == b else prefix.rstrip(".")


def check_header(path, data, fmt: str, version: int, what: str,
                 variant: Union[str, VariantConfig, None]) -> None:
    """Raise :class:`CheckpointError` unless ``data`` is a ``fmt`` header this code reads.

    Its ``format`` must be ``fmt``, its ``version`` at most ``version``, and with
    ``variant`` its ``architecture`` that variant's.  ``what`` names the file kind.
    """
    if not isinstance(data, dict) or data.get("format") != fmt:
        raise CheckpointError(f"{path} is not a gatgs_ros policy {what}")
    if int(data.get("version", 0)) > version:
        raise CheckpointError(f"{path} has {what} version {data.get('version')}; this "
                              f"gatgs_ros reads up to {version}")
    if variant is not None:
        v = as_variant(variant)
        arch, want = data["architecture"], v.architecture()
        if arch != want:
            raise CheckpointError(
                f"{path} (trained as {data.get('variant')}) does not fit variant {v.name}: "
                f"'{architecture_diff(arch, want)}' differs")


def load_checkpoint(path, variant: Union[str, VariantConfig, None] = None
                    ) -> Tuple[Any, Dict[str, Any]]:
    """Read a checkpoint; returns ``(net in eval mode, the whole checkpoint dict)``.

    With ``variant`` the stored architecture must equal that variant's (e.g. a
    ``gat_gs`` checkpoint serves ``gat_gs_nos``, not ``gat_g`` if sizes differ).
    """
    import torch  # noqa: PLC0415 (this module is imported by torch-free agents too)

    from .model import PolicyNet  # noqa: PLC0415

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unreadable file is "corrupt"
        raise CheckpointError(f"cannot read checkpoint {path}: {err}") from None
    check_header(path, data, FORMAT, VERSION, "checkpoint", variant)
    net = PolicyNet(data["architecture"])
    try:
        net.load_state_dict(data["state_dict"])
    except (RuntimeError, KeyError) as err:
        raise CheckpointError(f"{path}: weights do not fit the stored architecture: "
                              f"{err}") from None
    return net.eval(), data
