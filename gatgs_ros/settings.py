"""The typed settings every program resolves once from ``config/`` and passes down.

Library code (``core``, ``policy``, ``evaluation``, ``training``) takes its
settings as arguments and never reads YAML; the entry points (the ``gatgs``
subcommands, each node's ``main``, the benchmarks, the tests) build them here
from :func:`gatgs_ros.config.load_config`, whose strict checks (unknown keys,
wrong types) they inherit.  A variant named by a string is resolved here too:
:func:`load_variant` is the one place a name becomes a :class:`VariantConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional

from .config import load_config, load_preset, share_dir
from .core.arbiter import ShieldSettings
from .core.ecbs import SearchLimits
from .core.episode_settings import SimSettings
from .core.reference import TimeLimitRule


@dataclass(frozen=True)
class ExpertSettings:
    """``config/expert.yaml``: the limits of the ECBS expert and of plain CBS."""

    ecbs: SearchLimits
    cbs: SearchLimits


def _limits(section: Mapping, w: float = 1.0) -> SearchLimits:
    return SearchLimits(time_limit_s=float(section["time_limit_s"]),
                        node_limit=int(section["node_limit"]),
                        clock_check_every=int(section["clock_check_every"]), w=float(w))


def expert_settings(overrides: Optional[dict] = None) -> ExpertSettings:
    """Return ``config/expert.yaml`` (with ``overrides`` in its layout), typed."""
    doc = load_config("expert", overrides)
    return ExpertSettings(ecbs=_limits(doc["ecbs"], doc["ecbs"]["w"]), cbs=_limits(doc["cbs"]))


def sim_settings(overrides: Optional[dict] = None) -> SimSettings:
    """Return ``config/sim.yaml`` (with ``overrides`` in its layout), typed.

    The expert solve of an episode uses ``expert_time_limit_s`` when it is set,
    else ``config/expert.yaml``'s ECBS budget.
    """
    doc = load_config("sim", overrides)
    ecbs = expert_settings().ecbs
    return SimSettings(
        shielding=ShieldSettings.from_config(doc["shielding"]),
        time_limit=TimeLimitRule(float(doc["time_limit_factor"]), float(doc["fallback_factor"])),
        expert=ecbs.within(doc["expert_time_limit_s"]),
        validate=bool(doc["validate"]), torch_threads=int(doc["torch_threads"]))


def variant_names() -> List[str]:
    """List the variants defined in ``config/policy.yaml``, in file order."""
    return list(load_config("policy").get("variants", {}))


def load_variant(name: str, overrides: Optional[Dict[str, Any]] = None):
    """Resolve variant ``name`` from ``config/policy.yaml`` (``overrides`` merged first).

    ``overrides`` has the file's layout, e.g. ``{"switching": {"delta": 2}}`` or
    ``{"variants": {"gat_gs": {"strategy_switch": False}}}``.
    """
    from .policy.variants import variant_from_config  # noqa: PLC0415 (policy imports torch)

    return variant_from_config(load_config("policy", overrides or {}), name)


def as_variant(variant):
    """Return ``variant`` as a :class:`VariantConfig` (a name through :func:`load_variant`)."""
    return load_variant(variant) if isinstance(variant, str) else variant


def shipped_models_dir() -> Path:
    """Return the shipped checkpoints' folder (``models/`` of the source or share folder)."""
    return share_dir() / load_config("policy")["eval"]["models_dir"]


def dataset_config(preset: str = "default", overrides: Optional[Dict[str, Any]] = None
                   ) -> Mapping[str, Any]:
    """Return the ``dataset:`` section of ``config/training.yaml`` resolved for ``preset``.

    ``KeyError`` names the known presets for an unknown one.
    """
    return load_preset("training", "dataset", preset, overrides)


def train_config(preset: str = "default", overrides: Optional[Dict[str, Any]] = None
                 ) -> Mapping[str, Any]:
    """Return the ``train:`` section of ``config/training.yaml`` resolved for ``preset``.

    ``KeyError`` names the known presets for an unknown one.
    """
    return load_preset("training", "train", preset, overrides)


__all__ = ["ExpertSettings", "SearchLimits", "SimSettings", "TimeLimitRule", "as_variant",
           "dataset_config", "expert_settings", "load_variant", "shipped_models_dir",
           "sim_settings", "train_config", "variant_names"]
