"""grid_sim under ``arbitration:=negotiated``: the world applies the robots' moves, no planner.

The robots negotiate PIBT among themselves (:mod:`.negotiation_peer`) and each
reports the move it won; grid_sim only moves them.  It still checks every step
(:func:`gatgs_ros.core.shielding.shield`, the paper's rule): a move into a cell
another reporting robot takes, or a swap with one, would be a bug of the protocol,
so it is refused (the robot stays), logged and counted (``refused_moves``).  A robot
whose action misses the step deadline stays, as in every mode; the moves that
counted on it leaving its cell are refused too and counted apart
(``held_by_late``: a fault, not a bug).  It tells every robot
the map update the swap walks need (the dead ends a robot is parked in on its
goal) and counts the robots' negotiation messages by kind, on the wire.
"""

from __future__ import annotations

from collections import Counter
from typing import List, Sequence

from gatgs_msgs.msg import Negotiation

from gatgs_ros.core.grid import STAY, Cell, GridMap
from gatgs_ros.core.pibt import parked_dead_ends
from gatgs_ros.core.shielding import apply_actions, shield

from . import protocol
from .negotiation_peer import wire_qos


class NegotiatedWorld:
    """Apply and check the negotiated moves; count the negotiation."""

    def __init__(self, node, gmap: GridMap, vertex_tie: str, swap: bool):
        self.node, self.gmap, self.vertex_tie, self.swap = node, gmap, vertex_tie, swap
        self.messages: Counter = Counter()
        self.refused: List[dict] = []
        self.held_by_late = 0
        node.create_subscription(Negotiation, protocol.NEGOTIATION_TOPIC, self._count,
                                 wire_qos(), event_callbacks=protocol.lean_sub())

    def _count(self, msg: Negotiation) -> None:
        if msg.episode_id == self.node.episode_id and 0 <= msg.kind < len(
                protocol.NEGOTIATION_KINDS):
            self.messages[protocol.NEGOTIATION_KINDS[msg.kind]] += 1

    def parked(self, positions: Sequence[Cell], goals: Sequence[Cell]) -> List[Cell]:
        """Return the dead ends a robot stands on as its goal (with swap; else none)."""
        if not self.swap:
            return []
        return sorted(parked_dead_ends(self.gmap.adjacency(), positions, goals))

    def advance(self, step: int, positions: Sequence[Cell], actions: Sequence[int],
                reported: Sequence[bool]):
        """Move the robots by their negotiated actions; refuse (and log) any that conflict.

        ``reported[i]``: robot ``i``'s action came in time (else it stays).
        """
        safe = shield(self.gmap, positions, actions, self.vertex_tie)
        bugs = conflicting(positions, actions, safe, reported)
        for robot in bugs:
            self.refused.append({"step": int(step), "robot": robot,
                                 "action": int(actions[robot])})
            self.node.get_logger().error(
                f"step {step}: robot {robot}'s negotiated move {actions[robot]} conflicts "
                "with another robot's: refused (a bug of the negotiation)")
        self.held_by_late += sum(w != d for w, d in zip(actions, safe)) - len(bugs)
        return apply_actions(positions, safe)

    def summary(self) -> dict:
        """Return the result's ``negotiation`` part."""
        return {"messages_by_kind": dict(sorted(self.messages.items())),
                "messages": sum(self.messages.values()),
                "refused_moves": len(self.refused), "refused": self.refused[:20],
                "held_by_late": self.held_by_late}


def conflicting(positions: Sequence[Cell], actions: Sequence[int], safe: Sequence[int],
                reported: Sequence[bool]) -> List[int]:
    """Return the robots whose move the shield refused because of another *reported* move.

    A refused move that only followed a robot which did not report (it stays), or
    followed one refused in turn, is left out: the late robot explains it.
    """
    pos = [(int(p[0]), int(p[1])) for p in positions]
    target = apply_actions(pos, actions)
    here = {c: i for i, c in enumerate(pos)}
    out = []
    for r, (wanted, done) in enumerate(zip(actions, safe)):
        if wanted == done or wanted == STAY:
            continue
        others = [q for q in range(len(pos)) if q != r and reported[q]]
        occupant = here.get(target[r])
        if any(target[q] == target[r] for q in others) \
                or (occupant is not None and reported[occupant]
                    and (actions[occupant] == STAY or target[occupant] == pos[r])):
            out.append(r)
    return out
