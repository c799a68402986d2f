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

from gatgs_ros.config import load_config

from . import metrics
from .astar import DistanceCache


@dataclass
class ExpertReference:
    """What the time limit and ``f_v`` are measured against."""

    makespan: Optional[int]
    flowtime: Optional[int]
    reason: str


NOT_RUN = "not run"  # the reason of a reference no one solved for (``--no-expert``)


def no_expert() -> ExpertReference:
    """Return the reference of an episode run without an expert: no ``f_v``, no limit from it."""
    return ExpertReference(None, None, NOT_RUN)


def lower_bound(case, distances: DistanceCache) -> int:
    """Return the sum of the start-goal distances: no solution's sum of costs is lower."""
    return sum(distances.distance(s, g) for s, g in zip(case.starts, case.goals))


def expert_reference(case, distances: Optional[DistanceCache] = None,
                     time_limit: Optional[float] = None) -> ExpertReference:
    """Solve ``case`` with ECBS (limits from config) for its makespan and flowtime."""
    from .ecbs import solve_ecbs  # noqa: PLC0415 (heavy; only when needed)

    if time_limit is None:
        time_limit = load_config("sim").get("expert_time_limit_s")
    res = solve_ecbs(case.gmap, case.starts, case.goals, time_limit=time_limit,
                     distance_cache=distances)
    if not res.success:
        return ExpertReference(None, None, res.reason)
    return ExpertReference(metrics.makespan(res.paths, case.goals),
                           metrics.flowtime(res.paths, case.goals), "solved")


def episode_time_limit(case, expert: Optional[ExpertReference], distances: DistanceCache,
                       sim_config: dict) -> Tuple[int, str]:
    """Return an episode's limit in steps and its source (``expert`` or ``lower_bound``).

    ``time_limit_factor`` x the expert makespan; when ECBS found nothing,
    ``fallback_factor`` x the longest single-agent distance.
    """
    if expert is not None and expert.makespan is not None:
        return int(sim_config["time_limit_factor"] * max(expert.makespan, 1)), "expert"
    longest = max(distances.distance(s, g) for s, g in zip(case.starts, case.goals))
    return int(sim_config["fallback_factor"] * max(longest, 1)), "lower_bound"
