"""The bench's rows: which weights each method runs with, under which shield.

A row is a method under a shield (``gat_gs``, ``gat_gs+pibt``, the ``pibt``
baseline); its ``model_id`` names the weights and, for PIBT rows, the
preference rule, so a cached episode is reused only for the same weights and
the same rule.  Every checkpoint is checked here, in the main process, before
any episode runs in a worker.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Optional, Sequence, Tuple

from gatgs_ros.core.arbiter import IDLE
from gatgs_ros.core.episode_settings import SimSettings

from .rows import PIBT_SHIELDS, ROW_SHIELDS, row_name


class BenchError(ValueError):
    """A bench that cannot start: unknown preset or method, missing model file."""


@dataclass(frozen=True)
class ModelSpec:
    """One row: its variant's weights (a checkpoint or seeded random ones) and its shield.

    ``model_id`` names the weights and, for ``pibt`` rows, the preference rule, so
    a cached episode is reused only for the same weights and the same rule.
    ``variant`` is ``None`` for the non-learned baseline.
    """

    method: str
    path: Optional[str]
    model_id: str
    untrained_seed: Optional[int] = None
    variant: Optional[str] = None
    shield: str = IDLE


def row_settings(sim: SimSettings, shield: str) -> SimSettings:
    """Return the settings a row of ``shield`` (a key of ``ROW_SHIELDS``) runs with."""
    return sim.with_shielding(ROW_SHIELDS[shield])


def pibt_rule_id(settings) -> str:
    """Return a PIBT row's settings as a cache id (``pibt:sampled:T=1:seed=0:w=5:swap:hind``)."""
    rule = settings.rule
    weight = f":w={rule.distance_weight:g}" if rule.distance_weight else ""
    return f"pibt:{rule.kind}:T={rule.temperature:g}:seed={rule.seed}{weight}" \
        + pibt_options_id(settings)


def pibt_options_id(settings) -> str:
    """Return the PIBT options part of a cache id: ``:swap``, ``:hind``, both or neither."""
    return (":swap" if settings.swap else "") + (":hind" if settings.hindrance else "")


def model_specs(methods: Sequence[str], sim: SimSettings, models_dir: Optional[Path] = None,
                untrained: bool = False, untrained_seed: int = 0,
                shields: Sequence[str] = (IDLE,)) -> Dict[str, ModelSpec]:
    """One :class:`ModelSpec` per row (method x shield, plus the baseline under ``pibt``).

    :class:`BenchError` names every missing checkpoint, or the first that does
    not load as its method's variant (corrupt, another architecture): checked
    here, in the main process, before any episode runs in a worker.
    """
    from gatgs_ros.policy.checkpoint import (  # noqa: PLC0415
        CheckpointError, ModelNotFound, checkpoint_label, load_checkpoint, resolve_model_file)

    weights: Dict[str, Tuple[Optional[str], str]] = {}
    missing = []
    for method in methods:
        if untrained:
            weights[method] = (None, f"untrained:{untrained_seed}")
            continue
        try:
            path = resolve_model_file(method, models_dir)
        except ModelNotFound as err:
            missing.append(str(err))
            continue
        weights[method] = (str(path), checkpoint_label(path))
    if missing:
        raise BenchError("; ".join(missing) + " - train them, point --models at them, or "
                         "pass --untrained for a smoke run")
    for method, (path, _) in weights.items():
        if path is not None:
            try:
                load_checkpoint(path, method)
            except CheckpointError as err:
                raise BenchError(f"unusable model file for method {method}: {err}") from None
    specs = {}
    for shield in shields:
        pibt = row_settings(sim, shield).shielding if shield in PIBT_SHIELDS else None
        for method in methods:
            path, model_id = weights[method]
            row = row_name(method, shield)
            specs[row] = ModelSpec(row, path, model_id if pibt is None
                                   else f"{model_id}|{pibt_rule_id(pibt)}",
                                   untrained_seed if untrained else None, method, shield)
    for shield in shields:
        if shield in PIBT_SHIELDS:
            # the baseline draws its tie-breaks from the rule's seed and uses the swap
            # and hindrance settings, nothing else of the settings
            pibt = row_settings(sim, shield).shielding
            row = row_name(None, shield)
            specs[row] = ModelSpec(row, None,
                                   f"rule:pibt:seed={pibt.rule.seed}{pibt_options_id(pibt)}",
                                   None, None, shield)
    return specs
