"""Files in the field's own formats: MovingAI ``.map``/``.scen`` and a JSON solution.

So users can bring the standard MAPF benchmark maps, and our cases open in
other tools.  The files use MovingAI's convention ``x = column, y = row``, origin
top-left; this module is the only place that converts to our ``(row, col)``.

* ``.map``: lines ``type octile``, ``height H``, ``width W``, ``map``, then H rows
  of W characters: ``.`` ``G`` ``S`` passable, ``@`` ``O`` ``T`` ``W`` blocked.
* ``.scen``: ``version 1``, then one agent a line, tab-separated: bucket, map
  file, map width, map height, start x, start y, goal x, goal y, optimal length.
* solution ``.json``: ``{"map", "agents", "solver", "paths": [[[x, y], ...], ...],
  "makespan", "flowtime"}``, ``paths[i][t]`` agent i's cell at time t (trimmed:
  agents wait at their goals after their path ends), costs as in
  :mod:`gatgs_ros.core.metrics`.

Malformed files raise ``ValueError`` naming the file and line.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional, Tuple

import numpy as np

from .astar import DistanceCache
from .cases import Case, validate_case
from .grid import Cell, GridMap
from .metrics import flowtime, makespan

PASSABLE = frozenset(".GS")
BLOCKED = frozenset("@OTW")
FREE_CHAR, BLOCKED_CHAR = ".", "@"
SCEN_VERSION = "version 1"
SCEN_FIELDS = 9
# MovingAI groups scenario lines in buckets of this many length units.
SCEN_BUCKET_SIZE = 4


def _fail(path, line_no, message):
    where = f"{path}:{line_no}" if line_no else f"{path}"
    raise ValueError(f"{where}: {message}")


def _read_lines(path) -> List[str]:
    path = Path(path)
    try:
        return path.read_text().splitlines()
    except FileNotFoundError:
        raise FileNotFoundError(f"file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot read: {err}") from None


def read_map(path) -> GridMap:
    """Read a MovingAI ``.map`` file; the map is named after the file."""
    lines = _read_lines(path)
    header = {}
    line_no = 0
    for line_no, line in enumerate(lines, start=1):
        words = line.split()
        if not words:
            continue
        if words[0].lower() == "map" and len(words) == 1:
            break
        if len(words) != 2 or words[0].lower() not in ("type", "height", "width"):
            _fail(path, line_no, f"expected 'type', 'height', 'width' or 'map', got {line!r}")
        header[words[0].lower()] = words[1]
    else:
        _fail(path, line_no, "no 'map' line")
    try:
        height, width = int(header["height"]), int(header["width"])
    except KeyError as missing:
        _fail(path, line_no, f"header lacks {missing.args[0]!r}")
    except ValueError:
        _fail(path, line_no, "height and width must be integers")
    if height <= 0 or width <= 0:
        _fail(path, line_no, f"map size must be positive, got {height}x{width}")
    rows = lines[line_no:line_no + height]
    if len(rows) < height:
        _fail(path, len(lines), f"expected {height} map rows, found {len(rows)}")
    grid = np.zeros((height, width), dtype=np.uint8)
    for r, row in enumerate(rows):
        row_no = line_no + 1 + r
        row = row.rstrip("\r")
        if len(row) != width:
            _fail(path, row_no, f"expected {width} characters, found {len(row)}")
        for c, char in enumerate(row):
            if char in BLOCKED:
                grid[r, c] = 1
            elif char not in PASSABLE:
                _fail(path, row_no, f"unknown map character {char!r} in column {c}")
    extra = [i for i, line in enumerate(lines[line_no + height:], line_no + height + 1)
             if line.strip()]
    if extra:
        _fail(path, extra[0], f"text after the {height} map rows")
    return GridMap(grid, name=Path(path).stem)


def map_rows(gmap: GridMap) -> List[str]:
    """Return the map as text rows, ``@`` blocked and ``.`` free (the ``.map`` body)."""
    return ["".join(BLOCKED_CHAR if v else FREE_CHAR for v in row) for row in gmap.grid]


def write_map(gmap: GridMap, path) -> None:
    """Write ``gmap`` as a MovingAI ``.map`` file (``.`` free, ``@`` blocked)."""
    rows = map_rows(gmap)
    text = ["type octile", f"height {gmap.height}", f"width {gmap.width}", "map", *rows]
    Path(path).write_text("\n".join(text) + "\n")


def _scen_entries(path, num_agents: Optional[int] = None):
    """First ``num_agents`` agent lines: ``(line number, map, width, height, start, goal)``."""
    lines = _read_lines(path)
    if not lines or lines[0].split() not in (["version", "1"], ["version", "1.0"]):
        _fail(path, 1, f"expected {SCEN_VERSION!r} on the first line")
    if num_agents is not None and num_agents <= 0:
        raise ValueError(f"number of agents must be positive, got {num_agents}")
    entries = []
    for line_no, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.split("\t") if "\t" in line else line.split()
        if len(fields) != SCEN_FIELDS:
            _fail(path, line_no, f"expected {SCEN_FIELDS} tab-separated fields, "
                  f"found {len(fields)}")
        try:
            width, height, sx, sy, gx, gy = (int(f) for f in fields[2:8])
            float(fields[8])
        except ValueError:
            _fail(path, line_no, "sizes and coordinates must be integers, "
                  "the optimal length a number")
        entries.append((line_no, fields[1], width, height, (sy, sx), (gy, gx)))
    if not entries:
        _fail(path, None, "holds no agents")
    if num_agents is not None:
        if num_agents > len(entries):
            _fail(path, None, f"holds {len(entries)} agents, {num_agents} asked for")
        entries = entries[:num_agents]
    for line_no, name, *_ in entries:
        if name != entries[0][1]:
            _fail(path, line_no, f"map {name!r} differs from the first line's {entries[0][1]!r}")
    return entries


def read_scen(path, num_agents: Optional[int] = None) -> Tuple[List[Cell], List[Cell], str]:
    """Read a ``.scen`` file: ``(starts, goals, map name)`` of its first ``num_agents`` agents."""
    entries = _scen_entries(path, num_agents)
    return [e[4] for e in entries], [e[5] for e in entries], entries[0][1]


def write_scen(case: Case, path, map_filename: str) -> None:
    """Write ``case`` as a ``.scen`` file that refers to the map ``map_filename``."""
    cache = DistanceCache(case.gmap)
    lines = [SCEN_VERSION]
    for (sr, sc), (gr, gc) in zip(case.starts, case.goals):
        length = cache.distance((sr, sc), (gr, gc))
        fields = [length // SCEN_BUCKET_SIZE, map_filename, case.gmap.width, case.gmap.height,
                  sc, sr, gc, gr, length]
        lines.append("\t".join(str(f) for f in fields))
    Path(path).write_text("\n".join(lines) + "\n")


def load_case(map_path, scen_path, num_agents: Optional[int] = None,
              allow_overlap: bool = False) -> Case:
    """Read a map and its scenario's first ``num_agents`` agents as a validated :class:`Case`.

    Raises ``ValueError`` for malformed files, a scenario whose size differs
    from the map's, and :class:`~gatgs_ros.core.cases.InvalidCaseError` for an
    invalid case (see :func:`~gatgs_ros.core.cases.validate_case`).
    """
    gmap = read_map(map_path)
    entries = _scen_entries(scen_path, num_agents)
    for line_no, _, width, height, *_ in entries:
        if (width, height) != (gmap.width, gmap.height):
            _fail(scen_path, line_no, f"scenario is for a {width}x{height} map, "
                  f"{map_path} is {gmap.width}x{gmap.height} (width x height)")
    case = Case(gmap, tuple(e[4] for e in entries), tuple(e[5] for e in entries),
                name=Path(scen_path).stem)
    validate_case(case, allow_overlap=allow_overlap)
    return case


def write_solution(path, map_name: str, solver: str, paths, goals) -> None:
    """Write ``paths`` (``(row, col)`` cells) as a solution JSON file, one path a line."""
    header = {"map": map_name, "agents": len(paths), "solver": solver,
              "makespan": makespan(paths, goals), "flowtime": flowtime(paths, goals)}
    lines = ["{"] + [f"  {json.dumps(key)}: {json.dumps(value)}," for key, value in header.items()]
    lines.append('  "paths": [')
    lines.append(",\n".join("    " + json.dumps([[int(c), int(r)] for r, c in path])
                            for path in paths))
    lines += ["  ]", "}"]
    Path(path).write_text("\n".join(lines) + "\n")


def read_solution(path) -> dict:
    """Read a solution JSON file; its ``paths`` come back as lists of ``(row, col)`` cells."""
    lines = "\n".join(_read_lines(path))
    try:
        data = json.loads(lines)
    except json.JSONDecodeError as err:
        _fail(path, err.lineno, f"malformed JSON: {err.msg}")
    if not isinstance(data, dict):
        _fail(path, None, "a solution must be a JSON object")
    missing = [k for k in ("map", "agents", "solver", "paths", "makespan", "flowtime")
               if k not in data]
    if missing:
        _fail(path, None, f"missing keys: {', '.join(missing)}")
    paths = []
    for agent, raw in enumerate(data["paths"]):
        try:
            paths.append([(int(y), int(x)) for x, y in raw])
        except (TypeError, ValueError):
            _fail(path, None, f"path {agent} is not a list of [x, y] pairs")
        if not paths[-1]:
            _fail(path, None, f"path {agent} is empty")
    if data["agents"] != len(paths):
        _fail(path, None, f"'agents' is {data['agents']} but there are {len(paths)} paths")
    return {**data, "paths": paths}
