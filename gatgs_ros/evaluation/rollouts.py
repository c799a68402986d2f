"""Roll methods out on one case against its expert reference: the loop of bench and eval.

``gatgs bench`` (one method per task, the expert from its cache) and
``gatgs eval`` (every variant on each case of a folder through :func:`evaluate`, the
expert solved here) both run an episode through :func:`roll_out` (lifelong:
:func:`roll_out_lifelong`), so the time limit, ``f_v`` and the CPU time are
measured one way.  Imports torch (the policy's simulator).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator, Mapping, Optional, Tuple

from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.episode_settings import SimSettings
from gatgs_ros.core.reference import ExpertReference, expert_reference, no_expert
from gatgs_ros.policy.api import Policy
from gatgs_ros.core.episode_result import EpisodeResult
from gatgs_ros.policy.simulator import simulate, simulate_lifelong


@dataclass(frozen=True)
class Rollout:
    """One method's episode on one case, and the CPU seconds the rollout took."""

    method: str
    result: EpisodeResult
    cpu_time: float


def roll_out(case, policies: Mapping[str, Optional[Policy]], settings: SimSettings,
             expert: Optional[ExpertReference] = None,
             distances: Optional[DistanceCache] = None,
             horizon: Optional[int] = None) -> Iterator[Rollout]:
    """Yield one :class:`Rollout` per ``method: policy`` (``None``: the pibt baseline).

    Every method runs against the same ``expert`` (solved here within
    ``settings.expert`` when not given) and shares the case's ``distances``;
    ``horizon`` fixes every episode's length (else the expert's makespan sets it).
    """
    distances = distances if distances is not None else DistanceCache(case.gmap)
    if expert is None:
        expert = expert_reference(case, settings.expert, distances)
    for method, policy in policies.items():
        cpu = time.process_time()
        result = simulate(case, policy, time_limit=horizon, expert=expert,
                          distances=distances, settings=settings)
        yield Rollout(method, result, time.process_time() - cpu)


def roll_out_lifelong(case, policies: Mapping[str, Optional[Policy]], settings: SimSettings,
                      tasks, horizon: int,
                      distances: Optional[DistanceCache] = None) -> Iterator[Rollout]:
    """:func:`roll_out` for lifelong episodes: every method gets the same ``tasks``."""
    distances = distances if distances is not None else DistanceCache(case.gmap)
    for method, policy in policies.items():
        cpu = time.process_time()
        result = simulate_lifelong(case, policy, tasks, horizon, distances=distances,
                                   settings=settings)
        yield Rollout(method, result, time.process_time() - cpu)


def evaluate(cases: Iterable, policies: Mapping[str, Optional[Policy]], settings: SimSettings,
             horizon: Optional[int] = None, solve_expert: bool = True,
             tasks_for: Optional[Callable] = None
             ) -> Iterator[Tuple[object, Rollout, Optional[ExpertReference]]]:
    """Every method on every case, in order: ``(case, rollout, expert)`` per episode.

    One-shot episodes run against the expert, solved here once per case
    (``solve_expert=False``: none, every case scored); with ``tasks_for(case)``
    the episodes are lifelong over ``horizon`` steps and the expert is ``None``.
    """
    for case in cases:
        distances = DistanceCache(case.gmap)
        if tasks_for is not None:
            tasks = tasks_for(case)
            for rollout in roll_out_lifelong(case, policies, settings, tasks, horizon,
                                             distances):
                yield case, rollout, None
            continue
        expert = (expert_reference(case, settings.expert, distances) if solve_expert
                  else no_expert())
        for rollout in roll_out(case, policies, settings, expert=expert,
                                distances=distances, horizon=horizon):
            yield case, rollout, expert
