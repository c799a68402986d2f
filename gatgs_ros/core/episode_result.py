"""One episode's result, however it ran: in process (``simulate``) or over ROS (grid_sim).

Both runtimes fill the same fields, so "the ROS fleet equals the in-process
simulator" compares two values of one type, and every reader (``gatgs render``,
the ROS benchmarks) reads one shape.  The case travels as data (``map`` rows,
``starts``, ``goals``): a result is drawn or replayed from itself, never from a
label.  What only one runtime knows lives beside the shared fields: the
in-process per-step records (``modes``, ``transfers``, ``asked``) and grid_sim's
books (``runtime``: request counters, lost robots, cross-check, wall times),
which the JSON holds at its top level.

Cells are ``(row, col)`` tuples in memory and ``[row, col]`` lists in JSON.
"""

from __future__ import annotations

import json
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import Any, Dict, List, Mapping, Optional

from .grid import Cell


@dataclass
class EpisodeResult:
    """One episode: the case, the outcome, the trajectories and the communication."""

    case: str  # the case's name (in process) or its source (grid_sim)
    variant: Optional[str]  # the method: a variant or ``pibt`` (grid_sim: None, the robots')
    shield: str  # the shield that made the moves safe (``idle`` or ``pibt``)
    success: bool
    paths: List[List[Cell]]
    comm_frequency: int  # the paper's c_f: features received, over steps and robots
    transfers_per_agent: List[int]
    makespan: int
    flowtime: int
    steps: int
    time_limit: int
    time_limit_source: str
    expert_makespan: Optional[int]
    expert_flowtime: Optional[int]
    flowtime_variation: Optional[float]
    wall_time: float  # seconds of the rollout (grid_sim: of its steps)
    map: List[str] = field(default_factory=list)  # rows, ``@`` blocked, ``.`` free
    starts: List[Cell] = field(default_factory=list)
    goals: List[Cell] = field(default_factory=list)
    message: str = ""
    soc_lower_bound: int = 0
    soc_ratio: Optional[float] = None
    # lifelong episodes only: per robot [row, col, step] of every goal reached, goals
    # reached per step, and each robot's goal at the end (reached if it has no next)
    reached: Optional[List[List[List[int]]]] = None
    throughput: Optional[float] = None
    final_goals: Optional[List[List[int]]] = None
    # in process only: per step, each robot's mode, features received and whom it asked
    modes: Optional[List[List[str]]] = None
    transfers: Optional[List[List[int]]] = None
    asked: Optional[List[List[List[int]]]] = field(default=None, repr=False)
    # grid_sim only: its books, at the JSON's top level
    runtime: Dict[str, Any] = field(default_factory=dict, repr=False)

    def to_dict(self, asked: bool = False) -> Dict[str, Any]:
        """JSON-able dict (``asked`` only if asked for: it is large)."""
        out = asdict(self)
        runtime = out.pop("runtime")
        out["paths"] = [[list(c) for c in path] for path in self.paths]
        out["starts"], out["goals"] = _lists(self.starts), _lists(self.goals)
        if not asked:
            out.pop("asked")
        clash = set(runtime) & set(out)
        if clash:
            raise ValueError(f"runtime keys shadow the result's own: {sorted(clash)}")
        out.update(runtime)
        return out

    def to_json(self, asked: bool = False, indent: Optional[int] = None) -> str:
        """Return the result as JSON (one line unless ``indent``)."""
        separators = (",", ":") if indent is None else None
        return json.dumps(self.to_dict(asked), indent=indent, separators=separators)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "EpisodeResult":
        """Read :meth:`to_dict`'s output; keys that are no field go to ``runtime``."""
        names = {f.name for f in fields(cls)} - {"runtime"}
        missing = [k for k in _REQUIRED if k not in data]
        if missing:
            raise ValueError(f"not an episode result: no {', '.join(missing)}")
        known = {k: v for k, v in data.items() if k in names}
        known["paths"] = [_cells(path) for path in known["paths"]]
        for key in ("starts", "goals"):
            if key in known:
                known[key] = _cells(known[key])
        return cls(**known, runtime={k: v for k, v in data.items() if k not in names})

    @classmethod
    def from_json(cls, text: str) -> "EpisodeResult":
        """Read :meth:`to_json`'s output (or a grid_sim ``result_file``)."""
        return cls.from_dict(json.loads(text))


def end_message(success: bool, time_limit: int) -> str:
    """Return how a one-shot episode ended, in the words both runtimes record."""
    return "every robot at its goal" if success else f"time limit {time_limit} reached"


def horizon_message(goals: int, horizon: int) -> str:
    """Return how a lifelong episode ended: its horizon and the goals reached."""
    return f"horizon {horizon} reached: {goals} goals, {goals / horizon:.3f} a step"


_REQUIRED = [f.name for f in fields(EpisodeResult)
             if f.default is MISSING and f.default_factory is MISSING]


def _lists(cells) -> List[List[int]]:
    return [list(c) for c in cells]


def _cells(cells) -> List[Cell]:
    return [(int(c[0]), int(c[1])) for c in cells]
