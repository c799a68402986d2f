"""Roll methods out on one case against its expert reference: the loop of bench and eval.

``gatgs bench`` (one method per task, the expert from its cache) and
``gatgs eval`` (every variant on each case of a folder, the expert solved here)
both run an episode through :func:`roll_out`, so the time limit, ``f_v`` and the
CPU time are measured one way.  Imports torch (the policy's simulator).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Iterator, Mapping, Optional

from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.reference import ExpertReference, expert_reference
from gatgs_ros.policy.api import Policy
from gatgs_ros.policy.simulator import EpisodeResult, simulate, simulate_lifelong


@dataclass(frozen=True)
class Rollout:
    """One method's episode on one case, and the CPU seconds the rollout took."""

    method: str
    result: EpisodeResult
    cpu_time: float


def roll_out(case, policies: Mapping[str, Optional[Policy]], sim_config: dict,
             expert: Optional[ExpertReference] = None,
             distances: Optional[DistanceCache] = None,
             horizon: Optional[int] = None) -> Iterator[Rollout]:
    """Yield one :class:`Rollout` per ``method: policy`` (``None``: the pibt baseline).

    Every method runs against the same ``expert`` (solved here with the limits of
    ``config/sim.yaml`` when not given) and shares the case's ``distances``;
    ``horizon`` fixes every episode's length (else the expert's makespan sets it).
    """
    distances = distances if distances is not None else DistanceCache(case.gmap)
    if expert is None:
        expert = expert_reference(case, distances)
    for method, policy in policies.items():
        cpu = time.process_time()
        result = simulate(case, policy, time_limit=horizon, expert=expert,
                          distances=distances, sim_config=sim_config)
        yield Rollout(method, result, time.process_time() - cpu)


def roll_out_lifelong(case, policies: Mapping[str, Optional[Policy]], sim_config: dict,
                      tasks, horizon: int,
                      distances: Optional[DistanceCache] = None) -> Iterator[Rollout]:
    """:func:`roll_out` for lifelong episodes: every method gets the same ``tasks``."""
    distances = distances if distances is not None else DistanceCache(case.gmap)
    for method, policy in policies.items():
        cpu = time.process_time()
        result = simulate_lifelong(case, policy, tasks, horizon, distances=distances,
                                   sim_config=sim_config)
        yield Rollout(method, result, time.process_time() - cpu)
