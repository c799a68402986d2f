"""The settings of one episode, typed and frozen: shield, time limit, expert, validation.

Read once from ``config/sim.yaml`` and ``config/expert.yaml`` where a program
starts (:func:`gatgs_ros.settings.sim_settings`) and passed down to the
simulator, ``grid_sim``, evaluation and training, which never read YAML
themselves.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Mapping, Optional

from .arbiter import ShieldSettings
from .ecbs import SearchLimits
from .reference import TimeLimitRule


@dataclass(frozen=True)
class SimSettings:
    """``config/sim.yaml`` resolved: how episodes are shielded, limited and checked.

    ``expert`` bounds the ECBS solve that sets an episode's time limit and its
    ``f_v`` reference; ``validate`` checks every finished episode with
    :mod:`gatgs_ros.core.validate`; ``torch_threads`` is the intra-op thread
    count of the programs that run the policy in process.
    """

    shielding: ShieldSettings
    time_limit: TimeLimitRule
    expert: SearchLimits
    validate: bool
    torch_threads: int

    def with_shielding(self, overrides: Optional[Mapping]) -> "SimSettings":
        """Return these settings with the non-``None`` shielding ``overrides`` (checked)."""
        if not overrides:
            return self
        return replace(self, shielding=ShieldSettings.from_config(self.shielding.as_dict(),
                                                                  overrides))

    def with_time_limit_factor(self, factor: float) -> "SimSettings":
        """Return these settings with ``factor`` x the expert's makespan as the limit."""
        return replace(self, time_limit=replace(self.time_limit, factor=float(factor)))
