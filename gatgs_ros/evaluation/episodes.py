"""Read one episode, whichever tool wrote it, into what ``gatgs render`` draws.

Accepted inputs:

* a **bench** results folder, or its ``cases.jsonl`` / ``episodes.jsonl``: the
  trajectory from ``episodes.jsonl`` (or the expert's paths from
  ``experts.jsonl``), the map, starts and goals from ``experts.jsonl``;
  ``--case`` is a case name (``20x20_10_0003``) or index, ``--method`` a method;
* an :class:`~gatgs_ros.core.episode_result.EpisodeResult` JSON, the in-process
  simulator's (``to_json``, ``gatgs eval --out`` lines) or grid_sim's
  (``result_file``): ``paths`` as ``[row, col]``, the case from its ``map``,
  ``starts`` and ``goals``, expert-guided moves from ``modes[t][i]`` or
  ``expert_guided_steps[i]``.  Files written before results carried the case
  (and grid_sim's older ``trajectories``) still load: the case then comes from
  ``--map``/``--scen``, a ``gatgs cases`` folder (``--cases-dir``), the preset
  and index in the case name (``<preset>_<index>``) with ``--seed``, or
  grid_sim's description of its case source (``preset P seed S case I``,
  ``MAP + SCEN (N agents)``).

Modes: the move of agent ``i`` from ``t`` to ``t + 1`` is expert-guided when
its mode at step ``t`` is ``"expert"``.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import List, Mapping, Optional, Sequence, Set, Tuple

from gatgs_ros.core.arbiter import IDLE
from gatgs_ros.core.cases import Case
from gatgs_ros.core.grid import Cell, GridMap
from gatgs_ros.core.metrics import pad_paths
from gatgs_ros.presets import PRESETS, generate_cases

from .bench_experts import case_from_record
from .rows import BASELINE, ROW_SEP, row_name
from .store import decode_paths, latest_by, read_jsonl

EXPERT_MODE = "expert"
EXPERT_MODE_CODE = 1


class EpisodeError(ValueError):
    """An input that names no drawable episode (one clear line for the CLI)."""


@dataclass
class Episode:
    """What a render needs: map, starts, goals, padded paths and expert-guided moves."""

    gmap: GridMap
    starts: List[Cell]
    goals: List[Cell]
    paths: List[List[Cell]]
    expert: List[Set[int]]
    title: str
    # A lifelong episode: per robot its goals in order, each with the step it was
    # reached (None: still open at the end).
    goal_track: Optional[List[List[Tuple[Cell, Optional[int]]]]] = None

    def goals_at(self, t: int) -> List[Cell]:
        """Each robot's goal at step ``t`` (a lifelong robot's changes once it is reached)."""
        if self.goal_track is None:
            return list(self.goals)
        return [next((g for g, s in track if s is None or s >= t), track[-1][0])
                for track in self.goal_track]

    def reached_by(self, t: int) -> int:
        """Goals reached at steps ``<= t`` (lifelong; 0 otherwise)."""
        return sum(1 for track in self.goal_track or () for _, s in track
                   if s is not None and s <= t)

    @property
    def steps(self) -> int:
        """Number of moves ``T`` (the paths hold ``T + 1`` cells)."""
        return len(self.paths[0]) - 1

    @property
    def success(self) -> bool:
        """Whether every agent ends at its goal."""
        return all(p[-1] == g for p, g in zip(self.paths, self.goals))


@dataclass
class CaseHints:
    """Where to find the case when the episode does not carry it."""

    map_file: Optional[str] = None
    scen_file: Optional[str] = None
    cases_dir: Optional[str] = None
    preset: Optional[str] = None
    seed: Optional[int] = None


def _cells(cells) -> List[Cell]:
    return [(int(c[0]), int(c[1])) for c in cells]


def _lines(path: Path) -> List[dict]:
    text = path.read_text()
    try:
        obj = json.loads(text)
    except json.JSONDecodeError:
        return list(read_jsonl(path))
    return [obj] if isinstance(obj, dict) else []


def load_episode(source, case: Optional[str] = None, method: Optional[str] = None,
                 hints: Optional[CaseHints] = None, shield: Optional[str] = None, *,
                 bench: Mapping) -> Episode:
    """Load the episode ``case`` x ``method`` of ``source`` (see the module doc).

    ``bench`` is ``config/bench.yaml`` (its file names, expert row and seed).
    ``shield`` (``idle`` / ``pibt``) picks the method's episode under that shield:
    the bench row ``method`` or ``method+pibt``, the eval line of that shield.
    """
    hints = hints or CaseHints()
    source = Path(source)
    if source.is_dir():
        return _from_bench(source, case, _bench_row(method, shield, bench), bench)
    if not source.is_file():
        raise EpisodeError(f"no such file or folder: {source}")
    records = _lines(source)
    if not records:
        raise EpisodeError(f"{source} holds no JSON object")
    if "preset" in records[0] and "index" in records[0]:
        return _from_bench(source.parent, case, _bench_row(method, shield, bench), bench)
    if shield is not None:
        records = [r for r in records if r.get("shield", IDLE) == shield]
        if not records:
            raise EpisodeError(f"{source} holds no episode under the {shield} shield")
    return _from_records(source, records, case, method, hints, int(bench["seed"]))


def _bench_row(method: Optional[str], shield: Optional[str], bench: Mapping) -> Optional[str]:
    """Return the bench row of ``method`` under ``shield`` (the expert, the baseline: one)."""
    if shield is None or method is None or method in (bench["expert_method"], BASELINE):
        return method
    return row_name(method.partition(ROW_SEP)[0], shield)


# -- bench folders -----------------------------------------------------------------


def _bench_file(folder: Path, name: str, bench: Mapping) -> Path:
    return folder / bench["files"][name]


def _match_case(record: dict, case: Optional[str]) -> bool:
    if case is None:
        return True
    return record["case"] == case or str(record["index"]) == str(case)


def _from_bench(folder: Path, case: Optional[str], method: Optional[str],
                bench: Mapping) -> Episode:
    expert_name = bench["expert_method"]
    if case is None or method is None:
        raise EpisodeError("a bench folder holds many episodes: give --case and --method")
    experts_file = _bench_file(folder, "experts", bench)
    experts = [r for r in read_jsonl(experts_file) if _match_case(r, case)]
    if not experts:
        raise EpisodeError(f"case {case!r} is not in {experts_file}")
    if method == expert_name:
        expert = experts[-1]
        if not expert["solved"]:
            raise EpisodeError(f"the expert did not solve {expert['case']} "
                               f"({expert['reason']})")
        encoded, guided, label = expert["paths"], [], expert_name
    else:
        episodes_file = _bench_file(folder, "episodes", bench)
        episodes = [r for r in read_jsonl(episodes_file, json.dumps(method))
                    if r["method"] == method and _match_case(r, case)]
        if not episodes:
            raise EpisodeError(f"no episode of method {method!r} on case {case!r} in "
                               f"{episodes_file}")
        episode = episodes[-1]
        by_key = latest_by(experts, lambda r: (r["preset"], r["seed"], r["index"]))
        expert = by_key.get((episode["preset"], episode["seed"], episode["index"]))
        if expert is None:
            raise EpisodeError(f"the case of {episode['case']} (seed {episode['seed']}) is "
                               "missing from experts.jsonl")
        encoded, guided, label = episode["paths"], episode["expert_steps"], method
    c = case_from_record(expert)
    paths = decode_paths(encoded, c.gmap.width)
    if paths and [p[0] for p in paths] != list(c.starts):
        raise EpisodeError(f"the episode of {c.name} does not start at the case's starts")
    return Episode(c.gmap, list(c.starts), list(c.goals), paths,
                   [set(g) for g in guided] or [set() for _ in paths], f"{c.name}  {label}")


# -- eval lines, EpisodeResult JSON, grid_sim results ------------------------------


def _paths_of(record: dict) -> List[List[Cell]]:
    raw = record.get("paths", record.get("trajectories"))
    if not raw:
        raise EpisodeError("the record has no paths (or trajectories)")
    return pad_paths([_cells(p) for p in raw])


def _expert_of(record: dict, agents: int) -> List[Set[int]]:
    out: List[Set[int]] = [set() for _ in range(agents)]
    for i, steps in enumerate(record.get("expert_guided_steps") or []):
        out[i].update(int(t) for t in steps)
    modes = record.get("modes")
    if modes:
        for t, step in enumerate(modes):
            for i, mode in enumerate(step):
                if mode in (EXPERT_MODE, EXPERT_MODE_CODE):
                    out[i].add(t)
    return out


def _select(records: Sequence[dict], case: Optional[str], method: Optional[str]) -> dict:
    def name(r):
        return r.get("variant", r.get("method"))

    chosen = [r for r in records
              if (case is None or str(r.get("case")) == str(case))
              and (method is None or name(r) == method)]
    if not chosen:
        known = sorted({f"{r.get('case')}/{name(r)}" for r in records})[:10]
        raise EpisodeError(f"no episode matches case {case!r} and method {method!r} "
                           f"(some there: {', '.join(known)})")
    if len(chosen) > 1 and (case is None or method is None):
        raise EpisodeError(f"{len(chosen)} episodes match: give --case and --method")
    return chosen[-1]


def _case_for(record: dict, paths, hints: CaseHints, source: Path, seed: int) -> Case:
    from gatgs_ros.core.movingai import load_case  # noqa: PLC0415

    name = str(record.get("case", ""))
    if "goals" in record and ("map" in record or "grid" in record):
        grid = record.get("grid", record.get("map"))
        if grid and isinstance(grid[0], str):
            grid = [[0 if ch in ".GS" else 1 for ch in row] for row in grid]
        return Case(GridMap(grid), tuple(_cells(record.get("starts", [p[0] for p in paths]))),
                    tuple(_cells(record["goals"])), name)
    agents = len(paths)
    if hints.map_file or hints.scen_file:
        if not (hints.map_file and hints.scen_file):
            raise EpisodeError("give both --map and --scen")
        return load_case(hints.map_file, hints.scen_file, agents, allow_overlap=True)
    if hints.cases_dir:
        return _from_cases_dir(Path(hints.cases_dir), name, agents)
    grid_sim = _grid_sim_case(name, agents)
    if grid_sim is not None:
        return grid_sim
    match = re.fullmatch(r"(.+)_(\d+)", name)
    preset = hints.preset or (match.group(1) if match else None)
    if preset in PRESETS and match:
        seed = hints.seed if hints.seed is not None else seed
        index = int(match.group(2))
        case = generate_cases(preset, index + 1, seed)[index]
        if list(case.starts) != [p[0] for p in paths]:
            raise EpisodeError(f"case {index} of {preset} with seed {seed} does not start "
                               f"where the episode does: pass --seed, or --map and --scen")
        return case
    raise EpisodeError(f"{source} does not carry the map of case {name!r}: pass --map and "
                       "--scen, --cases-dir, or --preset and --seed")


def _grid_sim_case(name: str, agents: int) -> Optional[Case]:
    """Rebuild the case a ``grid_sim`` result names (see ``ros.case_source.describe``)."""
    from gatgs_ros.core.movingai import load_case  # noqa: PLC0415

    match = re.fullmatch(r"preset (\S+) seed (-?\d+) case (\d+)", name)
    if match and match.group(1) in PRESETS:
        index = int(match.group(3))
        return generate_cases(match.group(1), index + 1, int(match.group(2)))[index]
    match = re.fullmatch(r"(.+) \+ (.+) \((?:\d+|all) agents\)", name)
    if match and Path(match.group(1)).is_file() and Path(match.group(2)).is_file():
        return load_case(match.group(1), match.group(2), agents, allow_overlap=True)
    return None


def _from_cases_dir(folder: Path, name: str, agents: int) -> Case:
    from gatgs_ros.core.movingai import load_case  # noqa: PLC0415

    index = folder / "index.json"
    if index.is_file():
        for entry in json.loads(index.read_text()).get("cases", []):
            if name in (entry.get("name"), Path(entry.get("scen", "")).stem):
                return load_case(folder / entry["map"], folder / entry["scen"], agents,
                                 allow_overlap=True)
    scen = folder / f"{name}.scen"
    if scen.is_file() and scen.with_suffix(".map").is_file():
        return load_case(scen.with_suffix(".map"), scen, agents, allow_overlap=True)
    raise EpisodeError(f"case {name!r} is not in {folder}")


def _from_records(source: Path, records: Sequence[dict], case: Optional[str],
                  method: Optional[str], hints: CaseHints, seed: int) -> Episode:
    record = _select(records, case, method)
    paths = _paths_of(record)
    c = _case_for(record, paths, hints, source, seed)
    if len(c.goals) != len(paths):
        raise EpisodeError(f"the episode has {len(paths)} agents but its case "
                           f"{len(c.goals)}")
    label = record.get("variant", record.get("method", ""))
    track = _goal_track(record, paths) if record.get("reached") is not None else None
    goals = [t[-1][0] for t in track] if track else list(c.goals)
    return Episode(c.gmap, [p[0] for p in paths], goals, paths,
                   _expert_of(record, len(paths)),
                   f"{record.get('case', c.name)}  {label}".strip(), track)


def _goal_track(record: dict, paths) -> List[List[Tuple[Cell, Optional[int]]]]:
    """Return a lifelong record's goals per robot: those reached with their steps, the open one."""
    finals = record.get("final_goals") or [None] * len(paths)
    tracks = []
    for hits, final, path in zip(record["reached"], finals, paths):
        track = [((int(r), int(c)), int(step)) for r, c, step in hits]
        if final is not None and (not track or track[-1][0] != tuple(final)):
            track.append(((int(final[0]), int(final[1])), None))
        tracks.append(track or [(path[0], None)])
    return tracks
