"""The arbiter of an episode: which shield turns the robots' wishes into safe moves.

Two shields, chosen by the ``shielding`` section of ``config/sim.yaml``:

* ``idle``: the paper's shield (section 4.6, :func:`gatgs_ros.core.shielding.shield`):
  every robot proposes one action, unsafe moves become "stay".
* ``pibt``: CS-PIBT: every robot hands in a full preference order
  (:mod:`gatgs_ros.core.preferences`) and PIBT (:mod:`gatgs_ros.core.pibt`)
  resolves conflicts by priority inheritance, so robots give way instead of
  freezing; with ``swap`` (the default) PIBT also lets two robots pass each
  other in a corridor instead of pushing each other back and forth, and with
  ``hindrance`` (the default) a robot picks, of equally good cells, the one
  fewer neighbours are heading for.

Who runs PIBT is the ``arbitration`` setting: ``central`` (one arbiter plans
every robot, :mod:`gatgs_ros.core.pibt`) or ``negotiated`` (the robots negotiate
it message by message, :mod:`gatgs_ros.core.negotiation`: the same moves, and
:attr:`Arbiter.messages` counts what it took).

The in-process :class:`~gatgs_ros.policy.api.Planner` and the ``grid_sim`` node
both step an :class:`Arbiter`, so both move the robots alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Mapping, Optional, Sequence

from .astar import DistanceCache
from .grid import Cell, GridMap
from .negotiation import Tally, negotiate_step
from .pibt import Priorities, pibt_step
from .preferences import PreferenceRule
from .shielding import VERTEX_TIES, shield

IDLE, PIBT = "idle", "pibt"  # the shields
SHIELDS = (IDLE, PIBT)
# The method name of the non-learned baseline: PIBT with distance-to-goal preferences.
BASELINE = PIBT
CENTRAL, NEGOTIATED = "central", "negotiated"  # who runs PIBT
ARBITRATIONS = (CENTRAL, NEGOTIATED)
SETTING_KEYS = ("shield", "vertex_tie", "preferences", "temperature", "seed",
                "distance_weight", "swap", "hindrance", "arbitration")


@dataclass(frozen=True)
class ShieldSettings:
    """A validated ``shielding`` section."""

    shield: str
    vertex_tie: str
    rule: PreferenceRule
    swap: bool = True
    hindrance: bool = True
    arbitration: str = CENTRAL

    @classmethod
    def from_config(cls, cfg: Mapping, overrides: Optional[Mapping] = None) -> "ShieldSettings":
        """Check ``cfg`` and the non-``None`` ``overrides``: unknown keys, bad values raise."""
        merged = dict(cfg)
        merged.update({k: v for k, v in (overrides or {}).items() if v is not None})
        unknown = sorted(set(merged) - set(SETTING_KEYS))
        if unknown:
            raise ValueError(f"unknown shielding key(s) {', '.join(unknown)}; "
                             f"known: {', '.join(SETTING_KEYS)}")
        missing = [k for k in SETTING_KEYS if k not in merged]
        if missing:
            raise ValueError(f"shielding key(s) missing: {', '.join(missing)}")
        if merged["shield"] not in SHIELDS:
            raise ValueError(f"shield must be one of {', '.join(SHIELDS)}, "
                             f"not {merged['shield']!r}")
        if merged["vertex_tie"] not in VERTEX_TIES:
            raise ValueError(f"vertex_tie must be one of {', '.join(VERTEX_TIES)}, "
                             f"not {merged['vertex_tie']!r}")
        for key in ("swap", "hindrance"):
            if not isinstance(merged[key], bool):
                raise ValueError(f"{key} must be true or false, not {merged[key]!r}")
        if merged["arbitration"] not in ARBITRATIONS:
            raise ValueError(f"arbitration must be one of {', '.join(ARBITRATIONS)}, "
                             f"not {merged['arbitration']!r}")
        return cls(merged["shield"], merged["vertex_tie"],
                   PreferenceRule(merged["preferences"], merged["temperature"], merged["seed"],
                                  merged["distance_weight"]), merged["swap"],
                   merged["hindrance"], merged["arbitration"])

    def as_dict(self) -> dict:
        """Return the section again, for results and cache keys."""
        return {"shield": self.shield, "vertex_tie": self.vertex_tie,
                "preferences": self.rule.kind, "temperature": self.rule.temperature,
                "seed": self.rule.seed, "distance_weight": self.rule.distance_weight,
                "swap": self.swap, "hindrance": self.hindrance,
                "arbitration": self.arbitration}


class Arbiter:
    """One episode's shield: call :meth:`resolve` once per step, in step order."""

    def __init__(self, settings: ShieldSettings, gmap: GridMap, goals: Sequence[Cell],
                 distances: Optional[DistanceCache] = None):
        self.settings = settings
        self.gmap = gmap
        self.goals = [(int(g[0]), int(g[1])) for g in goals]
        self.distances = distances if distances is not None else DistanceCache(gmap)
        self.priorities: Optional[Priorities] = None
        self.fields: Optional[list] = None
        self.messages: List[Tally] = []  # negotiated: each step's messages

    @property
    def kind(self) -> str:
        """``idle`` or ``pibt``."""
        return self.settings.shield

    def set_goal(self, robot: int, goal: Cell, position: Cell) -> None:
        """Give ``robot`` (now at ``position``) a new goal, between two steps (lifelong).

        As lifelong PIBT does, it starts again at the lowest priority: no waiting
        counted, its distance to the new goal as tie-break.
        """
        self.goals[robot] = (int(goal[0]), int(goal[1]))
        if self.fields is not None:
            self.fields[robot] = self.distances.field(self.goals[robot])
        if self.priorities is not None:
            self.priorities.restart(robot, self.distances.distance(position, self.goals[robot]))

    def resolve(self, positions: Sequence[Cell], actions: Sequence[int],
                preferences: Optional[Sequence[Optional[Sequence[int]]]] = None) -> List[int]:
        """Return the safe actions of one step.

        ``idle`` uses ``actions``; ``pibt`` uses ``preferences[i]`` (``None`` for
        a robot that sent none: it may only take ``actions[i]``).  The first
        call fixes the PIBT tie-break from the robots' start distances.
        """
        if self.kind == IDLE:
            return shield(self.gmap, positions, actions, self.settings.vertex_tie)
        pos = [(int(p[0]), int(p[1])) for p in positions]
        if self.priorities is None:
            self.priorities = Priorities(
                [self.distances.distance(p, g) for p, g in zip(pos, self.goals)])
        self.priorities.update([p == g for p, g in zip(pos, self.goals)])
        prefs = preferences if preferences is not None else [None] * len(pos)
        orders = [list(p) if p is not None else [int(a)] for p, a in zip(prefs, actions)]
        if self.settings.arbitration == NEGOTIATED:
            moves, tally = negotiate_step(self.gmap, pos, orders, self.priorities.waiting,
                                          self.priorities.base, self.goals,
                                          self.distances.field, self.settings.swap,
                                          self.settings.hindrance)
            self.messages.append(tally)
            return moves
        if not (self.settings.swap or self.settings.hindrance):
            return pibt_step(self.gmap, pos, orders, self.priorities.order())
        if self.fields is None:
            self.fields = [self.distances.field(g) for g in self.goals]
        return pibt_step(self.gmap, pos, orders, self.priorities.order(), self.goals,
                         self.fields, swap=self.settings.swap,
                         hindrance=self.settings.hindrance)
