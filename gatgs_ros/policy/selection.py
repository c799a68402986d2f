"""Selective communication (paper section 4.4.1): quadrants, then request-reply.

**Quadrant rule.**  Offsets ``(dr, dc)`` are relative to the agent, rows growing
downward.  The four quadrants of the FOV, counter-clockwise from the upper right:

* ``Q1``: ``dr <= 0 and dc >= 0`` (up-right)
* ``Q2``: ``dr <= 0 and dc <= 0`` (up-left)
* ``Q3``: ``dr >= 0 and dc <= 0`` (down-left)
* ``Q4``: ``dr >= 0 and dc >= 0`` (down-right)

so a cell on an axis (the agent's row or column) belongs to **both** adjacent
quadrants, and the agent's own cell to all four.  ``Q'_i`` is the union of the
quadrants holding the goal (or its boundary projection) and every cell of the
intercepted A* path except the agent's own cell (which would select everything).
GAT-S (no global static feature) uses the goal only.  An agent at its goal
selects nothing (it stays and does not decide).  ``N'_i`` are the visible agents
lying in at least one quadrant of ``Q'_i``.

**Request-reply.**  For each ``j`` in ``N'_i`` the agent blanks ``j``'s cell in
channel 3 (``o_{i,-j}``), runs CNN + MLP without aggregation, and requests
``j``'s feature only if the arg-max action differs from the one of its own
unmodified observation (Eq. 2); ``S_i`` are those ``j`` (Eq. 3).  The arg-max
takes the first maximal index on ties.  Counterfactuals are ordered by ``j``
ascending, and ``S_i`` is returned ascending.  The selection ``quadrants``
(variant GAT-GQ, not in the paper) stops after the first step: ``S_i = N'_i``.

Which model evaluations this needs is decided here (pure numpy); the numbers
come from :class:`gatgs_ros.policy.exact.ExactEngine`, which gives the same bits
whether one agent's counterfactuals are evaluated alone or with everyone's.
"""

from __future__ import annotations

from typing import Iterable, List, Sequence, Tuple

import numpy as np

from .observation import AGENTS, Neighbour, half_widths

Q1, Q2, Q3, Q4 = 1, 2, 4, 8  # bit flags

SELECTIONS = ("quadrant_counterfactual", "quadrants", "all_fov", "comm_range")


def quadrants_of(dr: int, dc: int) -> int:
    """Bit set of the quadrants holding offset ``(dr, dc)`` (axis cells: both sides)."""
    q = 0
    if dr <= 0 and dc >= 0:
        q |= Q1
    if dr <= 0 and dc <= 0:
        q |= Q2
    if dr >= 0 and dc <= 0:
        q |= Q3
    if dr >= 0 and dc >= 0:
        q |= Q4
    return q


def selected_quadrants(goal_offset: Tuple[int, int],
                       path_offsets: Iterable[Tuple[int, int]] = ()) -> int:
    """``Q'_i`` as a bit set: quadrants of the (projected) goal and of the path cells.

    The agent's own cell is skipped, in the path and as the goal.
    """
    q = 0
    for dr, dc in [tuple(goal_offset), *path_offsets]:
        if dr or dc:
            q |= quadrants_of(dr, dc)
    return q


def quadrant_candidates(neighbours: Sequence[Neighbour], quadrants: int) -> List[Neighbour]:
    """``N'_i``: the visible neighbours inside at least one of ``quadrants``, ids ascending."""
    return sorted((n for n in neighbours if quadrants_of(n[1], n[2]) & quadrants),
                  key=lambda n: n[0])


def within_range(neighbours: Sequence[Neighbour], radius: float) -> List[Neighbour]:
    """Return the neighbours within Euclidean ``radius`` cells, ids ascending."""
    r2 = float(radius) ** 2
    return sorted((n for n in neighbours if n[1] * n[1] + n[2] * n[2] <= r2),
                  key=lambda n: n[0])


def counterfactual_observations(obs: np.ndarray, candidates: Sequence[Neighbour],
                                fov: Sequence[int]) -> np.ndarray:
    """``[len(candidates), 4, r_h, r_w]``: ``o_{i,-j}`` for each candidate, in order."""
    hr, hc = half_widths(fov)
    out = np.repeat(obs[None], len(candidates), axis=0)
    for k, (_, dr, dc) in enumerate(candidates):
        out[k, AGENTS, hr + dr, hc + dc] = 0
    return out


def asked(own_actions, counterfactual_actions) -> np.ndarray:
    """Return Eq. 2 for many candidates at once: whether blanking each changes the action.

    ``counterfactual_actions[r]`` is the arg-max action without candidate ``r``,
    ``own_actions[r]`` (or one scalar) that of its owner's unmodified observation.
    """
    return np.asarray(counterfactual_actions) != np.asarray(own_actions)


def request_set(own_action: int, counterfactual_actions: Sequence[int],
                candidates: Sequence[Neighbour]) -> Tuple[int, ...]:
    """``S_i`` (Eq. 2-3): the candidates whose removal changes the arg-max action."""
    if len(counterfactual_actions) != len(candidates):
        raise ValueError("one counterfactual action per candidate is needed")
    ask = asked(int(own_action), np.asarray(counterfactual_actions, dtype=np.int64))
    return tuple(sorted(int(n[0]) for n, a in zip(candidates, ask) if a))
