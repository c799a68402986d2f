"""Maps and cases of the paper (sections 3 and 5.1): what a valid case is, and how to draw one.

A case is a map plus ``M`` start and goal cells.  The paper's rules: starts are
distinct, goals are distinct, no cell is used twice among the ``2M``, and each
goal is reachable from its start.  Random maps place
``round(density * h * w)`` obstacles uniformly; a preset may name a structured
layout of :mod:`gatgs_ros.core.maps` instead (the dense presets).  Everything
is drawn from a caller-supplied numpy ``Generator`` so a seed reproduces maps
and cases exactly.  The Table 1 ladder
and the dense presets are read from ``config/cases.yaml``.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Tuple

import numpy as np

from .astar import UNREACHABLE, DistanceCache
from .grid import Cell, GridMap
from .maps import GENERATORS

RANDOM_MAP = "random"  # a preset's map kind: scattered obstacles (the paper's maps)


class InvalidCaseError(ValueError):
    """A case that breaks one of the rules of a MAPF instance."""


def _cells(cells) -> Tuple[Cell, ...]:
    return tuple((int(c[0]), int(c[1])) for c in cells)


@dataclass(frozen=True, eq=False)
class Case:
    """One MAPF instance: a map, one start and one goal per agent."""

    gmap: GridMap
    starts: Tuple[Cell, ...]
    goals: Tuple[Cell, ...]
    name: str = ""

    def __post_init__(self):
        object.__setattr__(self, "starts", _cells(self.starts))
        object.__setattr__(self, "goals", _cells(self.goals))

    @property
    def num_agents(self) -> int:
        """Number of agents ``M``."""
        return len(self.starts)

    def key(self) -> tuple:
        """Return what makes two cases the same: map shape and cells, starts, goals."""
        return (self.gmap.grid.shape, self.gmap.grid.tobytes(), self.starts, self.goals)

    def __eq__(self, other):
        if not isinstance(other, Case):
            return NotImplemented
        return self.key() == other.key() and self.name == other.name

    def __hash__(self):
        return hash((self.key(), self.name))


def validate_case(case: Case, allow_overlap: bool = False) -> None:
    """Raise :class:`InvalidCaseError` naming the first broken rule of ``case``.

    ``allow_overlap`` lifts the paper's "no overlap among the 2M cells" rule for
    instances brought from elsewhere (MovingAI scenarios may put a start on
    another agent's goal); starts and goals must still be distinct among
    themselves.
    """
    gmap = case.gmap
    if len(case.starts) != len(case.goals):
        raise InvalidCaseError(
            f"{len(case.starts)} starts but {len(case.goals)} goals")
    if case.num_agents == 0:
        raise InvalidCaseError("a case needs at least one agent")
    free = int((gmap.grid == 0).sum())
    needed = case.num_agents if allow_overlap else 2 * case.num_agents
    if needed > free:
        raise InvalidCaseError(
            f"{case.num_agents} agents need {needed} distinct free cells "
            f"but the map has only {free}")
    for kind, cells in (("start", case.starts), ("goal", case.goals)):
        seen = {}
        for agent, cell in enumerate(cells):
            if not gmap.in_bounds(cell):
                raise InvalidCaseError(
                    f"{kind} {cell} of agent {agent} is off the "
                    f"{gmap.height}x{gmap.width} map")
            if not gmap.is_free(cell):
                raise InvalidCaseError(f"{kind} {cell} of agent {agent} is on an obstacle")
            if cell in seen:
                raise InvalidCaseError(
                    f"duplicate {kind}s: agents {seen[cell]} and {agent} share {cell}")
            seen[cell] = agent
    if not allow_overlap:
        goal_owner = {cell: agent for agent, cell in enumerate(case.goals)}
        for agent, cell in enumerate(case.starts):
            if cell in goal_owner:
                owner = goal_owner[cell]
                whose = "its own" if owner == agent else f"agent {owner}'s"
                raise InvalidCaseError(f"start {cell} of agent {agent} is {whose} goal")
    cache = DistanceCache(gmap)
    for agent, (start, goal) in enumerate(zip(case.starts, case.goals)):
        if cache.distance(start, goal) == UNREACHABLE:
            raise InvalidCaseError(
                f"goal {goal} of agent {agent} is unreachable from its start {start}")


def random_map(height: int, width: int, density: float, rng: np.random.Generator) -> GridMap:
    """Draw a ``height x width`` map with ``round(density * h * w)`` obstacles, uniformly."""
    if height <= 0 or width <= 0:
        raise ValueError(f"map size must be positive, got {height}x{width}")
    if not 0.0 <= density < 1.0:
        raise ValueError(f"obstacle density must be in [0, 1), got {density}")
    cells = height * width
    obstacles = int(round(density * cells))
    grid = np.zeros(cells, dtype=np.uint8)
    grid[rng.choice(cells, size=obstacles, replace=False)] = 1
    return GridMap(grid.reshape(height, width))


def component_labels(gmap: GridMap) -> np.ndarray:
    """Connected-component id of every free cell (-1 on obstacles)."""
    labels = np.full(gmap.grid.shape, -1, dtype=np.int32)
    cache = DistanceCache(gmap)
    label = 0
    for cell in gmap.free_cells():
        if labels[cell] < 0:
            labels[cache.field(cell) != UNREACHABLE] = label
            label += 1
    return labels


def random_case(gmap: GridMap, num_agents: int, rng: np.random.Generator, name: str = "") -> Case:
    """Draw ``num_agents`` start/goal pairs on ``gmap`` following the paper's rules.

    Cells are visited in one random order; each start takes the next unused
    cell, and its goal the last unused cell of the same connected component, so
    every goal is reachable and no cell is used twice.  A start whose component
    has no cell left is skipped.
    """
    free = gmap.free_cells()
    if num_agents <= 0:
        raise InvalidCaseError("a case needs at least one agent")
    if 2 * num_agents > len(free):
        raise InvalidCaseError(
            f"{num_agents} agents need {2 * num_agents} distinct free cells "
            f"but the map has only {len(free)}")
    labels = component_labels(gmap)
    order = [free[i] for i in rng.permutation(len(free))]
    by_component: Dict[int, List[Cell]] = {}
    for cell in order:
        by_component.setdefault(int(labels[cell]), []).append(cell)
    used = set()
    starts, goals = [], []
    for start in order:
        if len(starts) == num_agents:
            break
        if start in used:
            continue
        used.add(start)
        pool = by_component[int(labels[start])]
        while pool and pool[-1] in used:
            pool.pop()
        if not pool:
            continue
        goal = pool.pop()
        used.add(goal)
        starts.append(start)
        goals.append(goal)
    if len(starts) < num_agents:
        raise InvalidCaseError(
            f"cannot place {num_agents} agents with reachable goals on this map "
            f"(placed {len(starts)})")
    return Case(gmap, tuple(starts), tuple(goals), name)


@dataclass(frozen=True)
class Preset:
    """A named map kind and size, agent count and obstacle density (e.g. one row of Table 1).

    ``map`` is ``random`` (scattered obstacles at ``density``) or a generator of
    :mod:`gatgs_ros.core.maps` (``maze2``, ``warehouse``, ...; ``density`` unused).
    ``draws_per_case`` bounds the draws :func:`generate_cases` may spend per case.
    """

    name: str
    height: int
    width: int
    num_agents: int
    density: float
    map: str = RANDOM_MAP
    draws_per_case: int = field(kw_only=True)

    def __post_init__(self):
        if self.map != RANDOM_MAP and self.map not in GENERATORS:
            raise ValueError(f"preset {self.name}: unknown map {self.map!r} "
                             f"(known: {RANDOM_MAP}, {', '.join(GENERATORS)})")


def generate_cases(preset: Preset, count: int, seed: int) -> List[Case]:
    """``count`` cases of ``preset``, each on a fresh random map, reproducible from ``seed``.

    Cases are named ``<preset>_<index>``; a draw identical to an earlier case is
    rejected and drawn again.  Cases are drawn in order from one stream, so the
    first ``n`` cases of a bigger count are the cases of count ``n``.
    """
    if count < 0:
        raise ValueError(f"case count must be non-negative, got {count}")
    rng = np.random.default_rng(seed)

    def draw(index: int) -> Case:
        if preset.map == RANDOM_MAP:
            gmap = random_map(preset.height, preset.width, preset.density, rng)
        else:
            layout = random.Random(int(rng.integers(1 << 62)))
            gmap = GridMap(GENERATORS[preset.map](layout, preset.height, preset.width))
        return random_case(gmap, preset.num_agents, rng, name=f"{preset.name}_{index:04d}")

    cases = draw_distinct_cases(draw, count, preset.draws_per_case)
    if len(cases) < count:
        raise RuntimeError(f"could not draw {count} distinct cases of {preset.name} in "
                           f"{max_draws(count, preset.draws_per_case)} draws")
    return cases


def max_draws(count: int, draws_per_case: int) -> int:
    """Return how many draws :func:`draw_distinct_cases` may spend on ``count`` cases."""
    return int(draws_per_case) * max(count, 1)


def draw_distinct_cases(draw: Callable[[int], Case], count: int,
                        draws_per_case: int) -> List[Case]:
    """Return up to ``count`` distinct valid cases, drawn one by one by ``draw(index)``.

    ``index`` is the number of cases kept so far (what the next one is named
    after).  A draw identical to a kept case is dropped and drawn again; after
    :func:`max_draws` draws the cases kept so far are returned, possibly fewer.
    A drawn case that breaks a rule raises :class:`InvalidCaseError`.
    """
    cases: List[Case] = []
    seen = set()
    for _ in range(max_draws(count, draws_per_case)):
        if len(cases) == count:
            break
        case = draw(len(cases))
        if case.key() in seen:
            continue
        validate_case(case)
        seen.add(case.key())
        cases.append(case)
    return cases
