"""Lifelong tasks: the goals a robot takes one after another.

A lifelong episode runs a fixed horizon; a robot that reaches its goal takes its
next one at once.  Two sources give the goals, behind one interface
(``first_goals()``, then ``next_goal(robot, k, previous)`` for goal ``k >= 1``):

* :class:`TaskList`, a **task file**: per robot an ordered list of goal cells,
  JSON ``{"goals": [[[row, col], ...], ...]}`` (one list per robot, in robot
  order).  A robot that has reached its last goal has no next one: it stays
  there and yields to the others (PIBT pushes it aside and it comes back).
* :class:`TaskStream`, a **seeded stream**: goal 0 is the case's goal; goal
  ``k >= 1`` is drawn uniformly from the free cells of the robot's connected
  region other than goal ``k - 1``, from the draws of ``(seed, robot, k)``
  (:func:`gatgs_ros.core.preferences.uniforms`), so the goals never depend on
  when a robot gets there, on the process or on the machine.

Both are plain data (no clock, no ROS), shared by the in-process simulator and
grid_sim, so a ROS run and an in-process run hand out the same goals.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

from .cases import component_labels
from .grid import Cell, GridMap
from .metrics import throughput
from .preferences import uniforms


class TaskError(ValueError):
    """A task file that cannot be used on its case (one line says why)."""


@dataclass(frozen=True)
class TaskList:
    """Goals read from a task file: ``goals[i]`` is robot ``i``'s list, first goal first."""

    goals: Tuple[Tuple[Cell, ...], ...]

    def first_goals(self) -> List[Cell]:
        """Return every robot's first goal."""
        return [own[0] for own in self.goals]

    def next_goal(self, robot: int, number: int, previous: Cell) -> Optional[Cell]:
        """Robot ``robot``'s goal ``number`` (>= 1), or ``None`` past its last."""
        own = self.goals[robot]
        return own[number] if number < len(own) else None


@dataclass(frozen=True)
class TaskStream:
    """Endless goals drawn per robot from ``(seed, robot, number)``."""

    seed: int
    first: Tuple[Cell, ...]
    regions: Tuple[Tuple[Cell, ...], ...]

    def first_goals(self) -> List[Cell]:
        """Return every robot's first goal (the case's)."""
        return list(self.first)

    def next_goal(self, robot: int, number: int, previous: Cell) -> Cell:
        """Robot ``robot``'s goal ``number`` (>= 1), given its goal ``number - 1``."""
        cells = self.regions[robot]
        if len(cells) < 2:
            return previous
        u = uniforms(self.seed, robot, number, 1)[0]
        k = min(int(u * (len(cells) - 1)), len(cells) - 2)
        skip = cells.index(previous) if previous in cells else len(cells)
        return cells[k + (k >= skip)]


def task_stream(gmap: GridMap, starts: Sequence[Cell], goals: Sequence[Cell],
                seed: int) -> TaskStream:
    """Return the stream of a case: each robot draws from the region of its start."""
    labels = component_labels(gmap)
    by_region: Dict[int, List[Cell]] = {}
    for cell in gmap.free_cells():
        by_region.setdefault(int(labels[cell]), []).append(cell)
    regions = tuple(tuple(by_region[int(labels[tuple(s)])]) for s in starts)
    return TaskStream(int(seed), tuple(tuple(g) for g in goals), regions)


def task_list(data: object, gmap: GridMap, starts: Sequence[Cell],
              source: str = "tasks") -> TaskList:
    """Check ``data`` (a task file's JSON) against the map and the robots' starts."""
    if not isinstance(data, dict) or set(data) != {"goals"}:
        raise TaskError(f"{source}: expected an object with one key, \"goals\"")
    goals = data["goals"]
    if not isinstance(goals, list) or len(goals) != len(starts):
        raise TaskError(f"{source}: \"goals\" must hold one list per robot ({len(starts)}), "
                        f"got {len(goals) if isinstance(goals, list) else type(goals).__name__}")
    labels = component_labels(gmap)
    out = []
    for robot, own in enumerate(goals):
        if not isinstance(own, list) or not own:
            raise TaskError(f"{source}: robot {robot}: expected a non-empty list of [row, col]")
        cells = []
        for k, cell in enumerate(own):
            if not (isinstance(cell, list) and len(cell) == 2
                    and all(isinstance(x, int) and not isinstance(x, bool) for x in cell)):
                raise TaskError(f"{source}: robot {robot} goal {k}: expected [row, col], "
                                f"got {json.dumps(cell)}")
            cell = (cell[0], cell[1])
            if not gmap.in_bounds(cell):
                raise TaskError(f"{source}: robot {robot} goal {k} {list(cell)} is off the "
                                f"{gmap.height}x{gmap.width} map")
            if not gmap.is_free(cell):
                raise TaskError(f"{source}: robot {robot} goal {k} {list(cell)} is an obstacle")
            if labels[cell] != labels[tuple(starts[robot])]:
                raise TaskError(f"{source}: robot {robot} goal {k} {list(cell)} cannot be "
                                f"reached from its start {list(starts[robot])}")
            cells.append(cell)
        out.append(tuple(cells))
    return TaskList(tuple(out))


def read_task_file(path, gmap: GridMap, starts: Sequence[Cell]) -> TaskList:
    """Read and check a task file; :class:`TaskError` names the file and the fault."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as err:
        raise TaskError(f"{path}: cannot read: {err.strerror}") from None
    except json.JSONDecodeError as err:
        raise TaskError(f"{path}: not JSON: {err.msg} (line {err.lineno})") from None
    return task_list(data, gmap, starts, str(path))


class GoalTracker:
    """Who works on which goal, and every goal reached: one lifelong episode's books.

    The in-process simulator and grid_sim both call :meth:`arrivals` with the
    robots' cells at step 0 and after every step, and hand each new goal it
    returns to their planner or arbiter, so both give out the same goals at the
    same steps.
    """

    def __init__(self, tasks):
        self.tasks = tasks
        self.goals: List[Cell] = [(int(g[0]), int(g[1])) for g in tasks.first_goals()]
        self.reached: List[List[List[int]]] = [[] for _ in self.goals]
        self.done = [False] * len(self.goals)

    def arrivals(self, positions: Sequence[Cell], step: int) -> List[Tuple[int, Cell]]:
        """Tick off the goals robots stand on at ``step``; return ``(robot, next goal)``.

        A robot with no goal left is done: it keeps its last goal (and stays there,
        yielding to the others).
        """
        given = []
        for i, cell in enumerate(positions):
            cell = (int(cell[0]), int(cell[1]))
            while not self.done[i] and cell == self.goals[i]:
                self.reached[i].append([cell[0], cell[1], int(step)])
                nxt = self.tasks.next_goal(i, len(self.reached[i]), self.goals[i])
                if nxt is None:
                    self.done[i] = True
                else:
                    self.goals[i] = (int(nxt[0]), int(nxt[1]))
                    given.append((i, self.goals[i]))
        return given

    def costs(self) -> Tuple[int, int]:
        """Return ``(makespan, flowtime)`` of the goals reached so far.

        The step of the last goal reached, and the sum over robots of the step each
        reached its last one (0 for a robot with none).
        """
        last = [r[-1][2] if r else 0 for r in self.reached]
        return max(last, default=0), sum(last)

    @property
    def finished(self) -> bool:
        """Whether every robot has reached every goal of its task list (never, for a stream)."""
        return all(self.done)

    def summary(self, horizon: int) -> dict:
        """Return the lifelong part of a result: goals reached, throughput, goals open."""
        return {"reached": self.reached, "throughput": throughput(self.reached, horizon),
                "final_goals": [list(g) for g in self.goals]}


def goal_problem(gmap: GridMap, robot: int, cell: Sequence[int], start: Cell,
                 reserved: Dict[Cell, int], labels=None) -> Optional[str]:
    """Why ``cell`` cannot be robot ``robot``'s goal now (``None``: it can).

    ``reserved`` maps the goal cells other robots are on their way to, to those
    robots; ``start`` is a cell of the robot's region (its cell now).  ``labels``:
    the map's :func:`component_labels`, made once by a caller that asks often.
    """
    cell = (int(cell[0]), int(cell[1]))
    if not gmap.in_bounds(cell):
        return f"{list(cell)} is off the {gmap.height}x{gmap.width} map"
    if not gmap.is_free(cell):
        return f"{list(cell)} is an obstacle"
    owner = reserved.get(cell)
    if owner is not None and owner != robot:
        return f"{list(cell)} is robot {owner}'s goal"
    labels = component_labels(gmap) if labels is None else labels
    if labels[cell] != labels[tuple(start)]:
        return f"{list(cell)} cannot be reached from robot {robot}'s cell {list(start)}"
    return None
