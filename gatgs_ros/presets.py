"""The named case presets of ``config/cases.yaml`` (Table 1, the dense and lifelong sets).

Read once, at import, by the programs and the evaluation reports that name
presets; :mod:`gatgs_ros.core.cases` itself only knows the :class:`Preset` type.
"""

from __future__ import annotations

from typing import Dict, List, Tuple, Union

from .config import load_config
from .core import cases as _cases
from .core.cases import Case, Preset


def _load() -> Tuple[Dict[str, Preset], Dict[str, Tuple[str, ...]]]:
    config = load_config("cases")
    density = float(config["obstacle_density"])
    draws = int(config["max_draws_per_case"])
    presets = {
        name: Preset(name=name, height=int(spec["height"]), width=int(spec["width"]),
                     num_agents=int(spec["num_agents"]),
                     density=float(spec.get("density", density)),
                     map=str(spec.get("map", _cases.RANDOM_MAP)), draws_per_case=draws)
        for name, spec in config["presets"].items()
    }
    groups = {group: tuple(config[group])
              for group in ("category_1", "category_2", "dense", "lifelong")}
    return presets, groups


PRESETS, GROUPS = _load()
CATEGORY_1, CATEGORY_2 = GROUPS["category_1"], GROUPS["category_2"]
DENSE, LIFELONG = GROUPS["dense"], GROUPS["lifelong"]


def get_preset(preset: Union[str, Preset]) -> Preset:
    """Look a preset up by name (a :class:`Preset` passes through)."""
    if isinstance(preset, Preset):
        return preset
    try:
        return PRESETS[preset]
    except KeyError:
        known = ", ".join(PRESETS)
        raise KeyError(f"unknown preset {preset!r} (known: {known})") from None


def generate_cases(preset: Union[str, Preset], count: int, seed: int) -> List[Case]:
    """``count`` cases of the preset named ``preset`` (see :mod:`gatgs_ros.core.cases`)."""
    return _cases.generate_cases(get_preset(preset), count, seed)
