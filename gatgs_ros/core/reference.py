"""The expert reference of an episode: ECBS's makespan and flowtime, and the time limit.

Section 5.3 measures every learned method against the ECBS expert: an episode
may run ``time_limit_factor`` x the expert's makespan, and the flowtime
variation compares with the expert's flowtime.  The in-process simulator, the
``grid_sim`` node, ``gatgs eval`` and the benchmarks all take both from here,
so they cannot disagree; importing it costs no torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

from . import metrics
from .astar import DistanceCache
from .ecbs import SearchLimits, solve_ecbs


@dataclass
class ExpertReference:
    """What the time limit and ``f_v`` are measured against."""

    makespan: Optional[int]
    flowtime: Optional[int]
    reason: str


@dataclass(frozen=True)
class TimeLimitRule:
    """How many steps an episode may run (``config/sim.yaml``, paper 5.3).

    ``factor`` x the expert's makespan; when the expert found nothing,
    ``fallback_factor`` x the longest single-agent distance.
    """

    factor: float
    fallback_factor: float

    def __post_init__(self):
        if self.factor <= 0 or self.fallback_factor <= 0:
            raise ValueError(f"time limit factors must be positive: {self}")


NOT_RUN = "not run"  # the reason of a reference no one solved for (``--no-expert``)


def no_expert() -> ExpertReference:
    """Return the reference of an episode run without an expert: no ``f_v``, no limit from it."""
    return ExpertReference(None, None, NOT_RUN)


def lower_bound(case, distances: DistanceCache) -> int:
    """Return the sum of the start-goal distances: no solution's sum of costs is lower."""
    return sum(distances.distance(s, g) for s, g in zip(case.starts, case.goals))


def expert_reference(case, limits: SearchLimits,
                     distances: Optional[DistanceCache] = None) -> ExpertReference:
    """Solve ``case`` with ECBS within ``limits`` for its makespan and flowtime."""
    res = solve_ecbs(case.gmap, case.starts, case.goals, limits,
                     distance_cache=distances)
    if not res.success:
        return ExpertReference(None, None, res.reason)
    return ExpertReference(metrics.makespan(res.paths, case.goals),
                           metrics.flowtime(res.paths, case.goals), "solved")


def episode_time_limit(case, expert: Optional[ExpertReference], distances: DistanceCache,
                       rule: TimeLimitRule) -> Tuple[int, str]:
    """Return an episode's limit in steps and its source (``expert`` or ``lower_bound``)."""
    if expert is not None and expert.makespan is not None:
        return int(rule.factor * max(expert.makespan, 1)), "expert"
    longest = max(distances.distance(s, g) for s, g in zip(case.starts, case.goals))
    return int(rule.fallback_factor * max(longest, 1)), "lower_bound"
