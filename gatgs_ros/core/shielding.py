"""Collision shielding (paper section 4.6, after Li et al. 2020): unsafe moves become "stay".

Pure logic (no torch, no ROS): the in-process simulator and the ``grid_sim`` node
both call :func:`shield`.  Given the agents' current cells (distinct) and the
actions they want, an agent's move is replaced by ``STAY`` when it would

1. leave the map or enter an obstacle;
2. swap cells with another moving agent (edge conflict);
3. enter a cell that another agent ends the step in: an agent that stays there
   (by choice or because it was itself shielded), or another agent entering it.

Rule 3 is applied until nothing changes (a fixpoint), so chains resolve: if the
head of a queue is blocked, every agent behind it stays too.  Each round only
turns moves into stays, so it ends after at most ``N`` rounds.  Following (moving
into a cell its occupant leaves in the same step) and rotations of three or
more agents are allowed, as in :mod:`gatgs_ros.core.validate`.

Tie-break when several movers want the same free cell that no agent ends the
step in (``vertex_tie``):

* ``"lowest_id"`` (default): the mover with the lowest agent id keeps its move,
  the others stay.  The winner is chosen per round, so if the winner is itself
  stopped later (its own chain blocks), the cell simply stays empty this step;
  the losers do not get a second chance in the same step.
* ``"all_stay"``: all of them stay (Li et al.).

The result is always valid under :func:`gatgs_ros.core.validate.first_violation`:
every final cell is free and on the map, no two agents end in one cell, and no
two agents swap.
"""

from __future__ import annotations

from typing import Dict, List, Sequence

from .grid import DELTAS, STAY, Cell, GridMap

VERTEX_TIES = ("lowest_id", "all_stay")


def shield(
    gmap: GridMap,
    positions: Sequence[Cell],
    actions: Sequence[int],
    vertex_tie: str = "lowest_id",
) -> List[int]:
    """Return ``actions`` with every unsafe move replaced by ``STAY`` (see the module doc)."""
    if vertex_tie not in VERTEX_TIES:
        raise ValueError(f"vertex_tie must be one of {VERTEX_TIES}, not {vertex_tie!r}")
    if len(positions) != len(actions):
        raise ValueError(f"{len(positions)} positions but {len(actions)} actions")
    pos = [(int(p[0]), int(p[1])) for p in positions]
    if len(set(pos)) != len(pos):
        raise ValueError("two agents share a cell before shielding")
    out = [int(a) for a in actions]
    target: List[Cell] = []
    for i, (cell, action) in enumerate(zip(pos, out)):
        if not 0 <= action < len(DELTAS):
            raise ValueError(f"agent {i}: action {action} is not one of 0..{len(DELTAS) - 1}")
        dr, dc = DELTAS[action]
        nxt = (cell[0] + dr, cell[1] + dc)
        if action != STAY and not gmap.is_free(nxt):
            out[i] = STAY
            nxt = cell
        target.append(nxt)

    # Swaps: both agents stay.  A swap stays a swap whatever else happens, so
    # one pass before the fixpoint is enough.
    at = {cell: i for i, cell in enumerate(pos)}
    for i in range(len(pos)):
        if out[i] == STAY:
            continue
        j = at.get(target[i])
        if j is not None and j != i and out[j] != STAY and target[j] == pos[i]:
            out[i] = out[j] = STAY
            target[i], target[j] = pos[i], pos[j]

    changed = True
    while changed:
        changed = False
        claims: Dict[Cell, List[int]] = {}
        for i, cell in enumerate(target):
            claims.setdefault(cell, []).append(i)
        for cell, agents in claims.items():
            if len(agents) < 2:
                continue
            stayers = [i for i in agents if out[i] == STAY]
            movers = [i for i in agents if out[i] != STAY]
            if stayers or vertex_tie == "all_stay":
                losers = movers
            else:
                losers = sorted(movers)[1:]
            for i in losers:
                out[i] = STAY
                target[i] = pos[i]
                changed = True
    return out


def apply_actions(positions: Sequence[Cell], actions: Sequence[int]) -> List[Cell]:
    """Return the cells reached by ``actions`` from ``positions`` (no safety check)."""
    moved = []
    for cell, action in zip(positions, actions):
        dr, dc = DELTAS[int(action)]
        moved.append((int(cell[0]) + dr, int(cell[1]) + dc))
    return moved
