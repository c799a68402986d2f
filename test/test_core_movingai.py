"""MovingAI .map/.scen and solution JSON: round trips, the x/y convention, bad files."""

import json

import numpy as np
import pytest

from gatgs_ros.core.cases import Case, InvalidCaseError
from gatgs_ros.presets import generate_cases
from gatgs_ros.core.ecbs import solve_ecbs
from gatgs_ros.core.grid import GridMap
from gatgs_ros.settings import expert_settings
from gatgs_ros.core.movingai import (
    load_case, read_map, read_scen, read_solution, write_map, write_scen, write_solution)

MAP_TEXT = "type octile\nheight 3\nwidth 4\nmap\n.G@.\nT..O\n..WS\n"


def test_read_map_characters_and_name(tmp_path):
    path = tmp_path / "tiny.map"
    path.write_text(MAP_TEXT)
    gmap = read_map(path)
    assert gmap.name == "tiny"
    assert gmap.grid.tolist() == [[0, 0, 1, 0], [1, 0, 0, 1], [0, 0, 1, 0]]


def test_map_round_trip(tmp_path):
    case = generate_cases("20x20_10", 1, seed=1)[0]
    write_map(case.gmap, tmp_path / "m.map")
    assert (read_map(tmp_path / "m.map").grid == case.gmap.grid).all()
    assert (tmp_path / "m.map").read_text().splitlines()[:4] == [
        "type octile", "height 20", "width 20", "map"]


def test_scen_uses_x_for_columns(tmp_path):
    path = tmp_path / "s.scen"
    path.write_text("version 1\n0\tm.map\t4\t3\t3\t0\t1\t2\t4.0\n")
    starts, goals, map_name = read_scen(path)
    assert (starts, goals, map_name) == ([(0, 3)], [(2, 1)], "m.map")


def test_scen_round_trip_and_load_case(tmp_path):
    case = generate_cases("20x20_10", 1, seed=2)[0]
    write_map(case.gmap, tmp_path / "c.map")
    write_scen(case, tmp_path / "c.scen", "c.map")
    starts, goals, map_name = read_scen(tmp_path / "c.scen")
    assert (tuple(starts), tuple(goals), map_name) == (case.starts, case.goals, "c.map")
    assert read_scen(tmp_path / "c.scen", 3)[0] == list(case.starts[:3])
    loaded = load_case(tmp_path / "c.map", tmp_path / "c.scen", 10)
    assert loaded.key() == case.key() and loaded.name == "c"
    fields = (tmp_path / "c.scen").read_text().splitlines()[1].split("\t")
    assert fields[1:4] == ["c.map", "20", "20"] and len(fields) == 9


def test_solution_round_trip(tmp_path):
    case = generate_cases("20x20_10", 1, seed=3)[0]
    result = solve_ecbs(case.gmap, case.starts, case.goals, expert_settings().ecbs)
    write_solution(tmp_path / "sol.json", "c.map", "ecbs", result.paths, case.goals)
    data = read_solution(tmp_path / "sol.json")
    assert data["paths"] == result.paths
    assert (data["map"], data["agents"], data["solver"]) == ("c.map", 10, "ecbs")
    assert data["flowtime"] == result.sum_of_costs
    assert data["makespan"] == max(len(p) - 1 for p in result.paths)
    raw = json.loads((tmp_path / "sol.json").read_text())
    row, col = result.paths[0][0]
    assert raw["paths"][0][0] == [col, row]


@pytest.mark.parametrize("text, message", [
    ("type octile\nwidth 4\nmap\n....\n", "lacks 'height'"),
    ("type octile\nheight 2\nwidth 4\nmap\n....\n...\n", ":6: expected 4 characters"),
    ("type octile\nheight 1\nwidth 4\nmap\n..x.\n", ":5: unknown map character 'x'"),
    ("type octile\nheight 1\nwidth 4\n....\n", ":4: expected 'type'"),
    ("type octile\nheight 1\nwidth 4\n", "no 'map' line"),
    ("type octile\nheight 2\nwidth 4\nmap\n....\n", "expected 2 map rows"),
    ("type octile\nheight one\nwidth 4\nmap\n....\n", "integers"),
    ("type octile\nheight 1\nwidth 4\nmap\n....\n@@@@\n", ":6: text after"),
])
def test_malformed_map(tmp_path, text, message):
    path = tmp_path / "bad.map"
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as err:
        read_map(path)
    assert "bad.map" in str(err.value)


@pytest.mark.parametrize("text, message", [
    ("version 2\n", ":1: expected 'version 1'"),
    ("version 1\n0\tm.map\t4\t3\t3\t0\t1\n", ":2: expected 9 tab-separated fields"),
    ("version 1\n0\tm.map\t4\t3\t3\tzero\t1\t2\t4\n", ":2: sizes and coordinates"),
    ("version 1\n", "holds no agents"),
    ("version 1\n0\tm.map\t4\t3\t3\t0\t1\t2\t4\n0\tn.map\t4\t3\t2\t0\t1\t1\t4\n", ":3: map"),
])
def test_malformed_scen(tmp_path, text, message):
    path = tmp_path / "bad.scen"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        read_scen(path)


def test_load_case_rejects_bad_cases(tmp_path):
    (tmp_path / "m.map").write_text(MAP_TEXT)
    scen = tmp_path / "s.scen"
    scen.write_text("version 1\n0\tm.map\t4\t3\t0\t0\t3\t0\t9\n")   # goal (0, 3) walled in
    with pytest.raises(InvalidCaseError, match="unreachable"):
        load_case(tmp_path / "m.map", scen)
    scen.write_text("version 1\n0\tm.map\t5\t3\t0\t0\t1\t1\t2\n")
    with pytest.raises(ValueError, match=":2: scenario is for a 5x3 map"):
        load_case(tmp_path / "m.map", scen)
    scen.write_text("version 1\n0\tm.map\t4\t3\t0\t0\t1\t1\t2\n")
    with pytest.raises(ValueError, match="holds 1 agents, 2 asked for"):
        load_case(tmp_path / "m.map", scen, 2)
    with pytest.raises(FileNotFoundError):
        read_map(tmp_path / "missing.map")


def test_malformed_solution(tmp_path):
    path = tmp_path / "sol.json"
    path.write_text('{"map": "m",\n "agents": 1,,}')
    with pytest.raises(ValueError, match="sol.json:2: malformed JSON"):
        read_solution(path)
    path.write_text('{"map": "m", "agents": 2, "solver": "x", "paths": [[[0, 0]]], '
                    '"makespan": 0, "flowtime": 0}')
    with pytest.raises(ValueError, match="'agents' is 2"):
        read_solution(path)
    path.write_text('{"map": "m"}')
    with pytest.raises(ValueError, match="missing keys"):
        read_solution(path)


def test_written_map_keeps_a_case_loadable(tmp_path):
    gmap = GridMap(np.array([[0, 0], [1, 0]], dtype=np.uint8))
    case = Case(gmap, ((0, 0),), ((1, 1),))
    write_map(gmap, tmp_path / "x.map")
    write_scen(case, tmp_path / "x.scen", "x.map")
    assert load_case(tmp_path / "x.map", tmp_path / "x.scen").starts == ((0, 0),)
    assert (tmp_path / "x.scen").read_text().splitlines()[1].endswith("\t2")
