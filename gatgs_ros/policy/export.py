"""Torch-free exports of checkpoints: the exact engine's arrays in one ``.npz`` file.

A robot's ``agent`` process needs only the exact engine
(:mod:`gatgs_ros.policy.exact_engine`), which runs on numpy; loading a ``.pt``
checkpoint needs torch (about 1.5 s of CPU and most of a process's memory).  An
export holds what :func:`gatgs_ros.policy.exact.read_net` reads from the
checkpoint's net (BatchNorm folded, float64, bit for bit), the variant and
architecture it was trained as, and the sha256 of the ``.pt`` it came from, so a
stale export beside a retrained checkpoint is refused.  Layout::

    __meta__        a JSON string: format, version, variant, architecture,
                    source (file name), source_sha256, kind, convs, params
    <array name>    the EngineSpec's arrays (``conv0.weight``, ``fc.bias``, ...)

Read with ``allow_pickle=False``: an export is plain arrays and text.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any, Dict, Tuple, Union

import numpy as np

from .checkpoint import CheckpointError, check_header, file_sha256
from .exact_engine import ConvGeometry, EngineSpec
from .variants import VariantConfig

FORMAT = "gatgs_ros.policy.export"
VERSION = 1
META = "__meta__"
SUFFIX = ".npz"


def export_path(checkpoint) -> Path:
    """Return where the export of ``checkpoint`` goes by default: beside it, ``.npz``."""
    return Path(checkpoint).with_suffix(SUFFIX)


def export_checkpoint(checkpoint, out=None) -> Path:
    """Write the export of the ``.pt`` ``checkpoint`` to ``out`` (default: beside it)."""
    from .checkpoint import load_checkpoint  # noqa: PLC0415 (imports torch)
    from .exact import read_net  # noqa: PLC0415 (imports torch)

    checkpoint = Path(checkpoint)
    net, data = load_checkpoint(checkpoint)
    spec = read_net(net)
    meta = {"format": FORMAT, "version": VERSION, "variant": data["variant"],
            "architecture": data["architecture"], "source": checkpoint.name,
            "source_sha256": file_sha256(checkpoint), "kind": spec.kind,
            "convs": [asdict(c) for c in spec.convs], "params": spec.params}
    out = export_path(checkpoint) if out is None else Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + f".tmp{os.getpid()}{SUFFIX}")
    np.savez_compressed(tmp, **{META: np.array(json.dumps(meta, sort_keys=True))},
                        **spec.arrays)
    os.replace(tmp, out)
    return out


def load_export(path, variant: Union[str, VariantConfig, None] = None, source=None
                ) -> Tuple[EngineSpec, Dict[str, Any]]:
    """Read an export; returns ``(EngineSpec, meta)``.

    With ``variant`` the stored architecture must be that variant's; with
    ``source`` (a ``.pt``) the export must have been made from its very bytes.  A
    missing, corrupt, foreign or stale file is one :class:`CheckpointError`.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"export not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as z:
            if META not in z.files:
                raise CheckpointError(f"{path} is not a gatgs_ros policy export")
            meta = json.loads(str(z[META]))
            arrays = {k: np.asarray(z[k], dtype=np.float64) for k in z.files if k != META}
    except CheckpointError:
        raise
    except Exception as err:  # noqa: BLE001 - any unreadable file is "corrupt"
        raise CheckpointError(f"cannot read export {path}: {err}") from None
    check_header(path, meta, FORMAT, VERSION, "export", variant)
    if source is not None and meta["source_sha256"] != file_sha256(source):
        raise CheckpointError(f"{path} was exported from another {meta['source']} than "
                              f"{source}: run gatgs export {source}")
    spec = EngineSpec(meta["kind"], [ConvGeometry(**c) for c in meta["convs"]], arrays,
                      dict(meta["params"]))
    return spec, meta
