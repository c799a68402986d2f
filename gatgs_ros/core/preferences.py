"""Per-robot preference orders over the five actions, the input of the PIBT shield.

CS-PIBT (Veerapaneni et al., ICAPS 2024) turns a learned policy's action
distribution into a full order of the five actions and lets PIBT
(:mod:`gatgs_ros.core.pibt`) pick the first one that is safe.  Two sources:

* **Logits** of a learned policy (:func:`logit_preferences`): moves off the map
  or into an obstacle are masked (they go last, in action order); the rest are
  ordered ``sorted`` (by logit, ties by action index, so the first one is the
  arg-max of the unmasked actions) or ``sampled`` without replacement from the
  softmax at ``temperature``.  Sampling uses the Gumbel-top-k trick (sorting
  ``logit / T + Gumbel`` draws from the softmax without replacement), so no
  softmax is formed.  With ``distance_weight`` w > 0 the logit of each action
  is first lowered by ``w`` times the change in distance to the goal it causes
  (a cost-to-go prior, as SSIL and MAGAT+ feed the policy one): the net was
  trained to name the expert's best action, not to rank the rest, and when
  PIBT needs a robot's second or third choice the distance ranks them better.
* **Distance to the goal** (:func:`distance_preferences`): robots in expert mode,
  robots at their goal, and the non-learned ``pibt`` baseline.  Actions are
  ordered by the true distance of the cell they reach, so a robot at its goal
  prefers to stay but can still be pushed aside.  Equally good actions are
  ordered by the robot's draws: with a fixed order (say "up" before "right")
  two robots in a dead-end corridor push each other back and forth forever,
  which random tie-breaking (as in Okumura's PIBT) avoids.

The draws are **decentralized and reproducible**: :func:`uniforms` is a
counter-based generator (SplitMix64 over the key ``(seed, robot, step, k)``),
so a lone ROS robot and the batched in-process simulator draw the same order
without sharing any state.  Written by hand because numpy's counter-based
``Philox`` costs about 15 us to key per robot and step (a millisecond a step at
100 robots); this is a few integer operations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .grid import DELTAS, NUM_ACTIONS, STAY, Cell, GridMap

PREFERENCE_KINDS = ("sorted", "sampled")
_MASK64 = (1 << 64) - 1


@dataclass(frozen=True)
class PreferenceRule:
    """How learned logits become an order: ``kind``, softmax ``temperature``, episode ``seed``."""

    kind: str = "sampled"
    temperature: float = 1.0
    seed: int = 0
    distance_weight: float = 0.0

    def __post_init__(self):
        if self.kind not in PREFERENCE_KINDS:
            raise ValueError(f"preferences must be one of {', '.join(PREFERENCE_KINDS)}, "
                             f"not {self.kind!r}")
        t = self.temperature
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) \
                or t <= 0:
            raise ValueError(f"temperature must be a finite number > 0, not {t!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"the preference seed must be an integer >= 0, not {self.seed!r}")
        w = self.distance_weight
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w) \
                or w < 0:
            raise ValueError(f"distance_weight must be a finite number >= 0, not {w!r}")
        # YAML and ROS parameters give 1 for 1.0: keep the numbers floats.
        object.__setattr__(self, "temperature", float(t))
        object.__setattr__(self, "distance_weight", float(w))


def _splitmix64(z: int) -> int:
    z = (z + 0x9E3779B97F4A7C15) & _MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK64
    return z ^ (z >> 31)


def uniforms(seed: int, robot: int, step: int, n: int = NUM_ACTIONS) -> List[float]:
    """Return ``n`` uniforms in ``(0, 1)``, a pure function of ``(seed, robot, step)``."""
    key = _splitmix64(_splitmix64(_splitmix64(int(seed)) ^ int(robot)) ^ int(step))
    return [((_splitmix64(key + k) >> 11) + 0.5) / 9007199254740992.0 for k in range(n)]


def allowed_actions(gmap: GridMap, cell: Cell) -> List[bool]:
    """Which of the five actions keep a robot in ``cell`` on free cells (stay always does)."""
    return [a == STAY or gmap.is_free((cell[0] + dr, cell[1] + dc))
            for a, (dr, dc) in enumerate(DELTAS)]


def logit_preferences(logits: Sequence[float], gmap: GridMap, cell: Cell,
                      rule: PreferenceRule, robot: int, step: int,
                      field: Optional[np.ndarray] = None) -> Tuple[int, ...]:
    """Return the full order of the five actions from one robot's logits (see the module doc).

    ``field`` (the robot's goal-distance field) is needed when ``rule.distance_weight > 0``.
    """
    allowed = allowed_actions(gmap, cell)
    scores = [float(x) for x in logits]
    if rule.distance_weight:
        here = int(field[cell[0], cell[1]])
        for a, (dr, dc) in enumerate(DELTAS):
            if allowed[a]:
                scores[a] -= rule.distance_weight * (int(field[cell[0] + dr, cell[1] + dc]) - here)
    if rule.kind == "sampled":
        t = float(rule.temperature)
        scores = [s / t - math.log(-math.log(u))
                  for s, u in zip(scores, uniforms(rule.seed, robot, step))]
    ranked = sorted((a for a in range(NUM_ACTIONS) if allowed[a]), key=lambda a: (-scores[a], a))
    return tuple(ranked + [a for a in range(NUM_ACTIONS) if not allowed[a]])


def distance_preferences(field: np.ndarray, gmap: GridMap, cell: Cell,
                         first: Optional[int] = None,
                         draws: Optional[Sequence[float]] = None) -> Tuple[int, ...]:
    """Order the five actions by the goal distance (``field``) of the cell each reaches.

    Ties go to ``first`` (e.g. the action along the robot's A* path), then to the
    smaller of ``draws`` (the robot's :func:`uniforms`; without them, the lower
    action index); masked moves come last.
    """
    allowed = allowed_actions(gmap, cell)
    dist = {}
    for a in range(NUM_ACTIONS):
        if allowed[a]:
            d = int(field[cell[0] + DELTAS[a][0], cell[1] + DELTAS[a][1]])
            dist[a] = d if d >= 0 else math.inf
    tie = draws if draws is not None else range(NUM_ACTIONS)
    ranked = sorted(dist, key=lambda a: (dist[a], a != first, tie[a], a))
    return tuple(ranked + [a for a in range(NUM_ACTIONS) if not allowed[a]])


def check_preferences(order: Sequence[int]) -> Optional[str]:
    """Return why ``order`` is not a permutation of the five actions, or ``None``."""
    if len(order) != NUM_ACTIONS or sorted(int(a) for a in order) != list(range(NUM_ACTIONS)):
        return f"preferences {list(order)} are not an order of the actions 0..{NUM_ACTIONS - 1}"
    return None
