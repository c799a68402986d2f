"""``gatgs cases`` and ``gatgs solve``: files written, exit codes, one-line errors."""

import json

import pytest

from gatgs_ros.cli.main import main
from gatgs_ros.core.movingai import load_case, read_solution
from gatgs_ros.core.validate import first_violation

CORRIDOR_MAP = "type octile\nheight 1\nwidth 5\nmap\n.....\n"


def _scen(*agents, size=(5, 1), map_name="m.map"):
    lines = ["version 1"] + [
        "\t".join(str(v) for v in (0, map_name, *size, sx, sy, gx, gy, 0))
        for (sx, sy), (gx, gy) in agents]
    return "\n".join(lines) + "\n"


@pytest.fixture
def cases_dir(tmp_path):
    out = tmp_path / "cases"
    assert main(["cases", "--preset", "20x20_10", "--count", "3", "--seed", "4",
                 "--out", str(out)]) == 0
    return out


def _error(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("gatgs: error: ")
    assert "Traceback" not in err
    return err


def test_cases_writes_pairs_and_an_index(cases_dir, tmp_path):
    names = sorted(p.name for p in cases_dir.iterdir())
    assert names == ["case_0000.map", "case_0000.scen", "case_0001.map", "case_0001.scen",
                     "case_0002.map", "case_0002.scen", "index.json"]
    index = json.loads((cases_dir / "index.json").read_text())
    assert (index["preset"], index["seed"], index["agents"]) == ("20x20_10", 4, 10)
    assert index["cases"][1] == {"name": "20x20_10_0001", "map": "case_0001.map",
                                 "scen": "case_0001.scen"}
    again = tmp_path / "again"
    main(["cases", "--preset", "20x20_10", "--count", "3", "--seed", "4", "--out", str(again)])
    for name in names:
        assert (again / name).read_bytes() == (cases_dir / name).read_bytes()


def test_cases_list(capsys):
    assert main(["cases", "--list"]) == 0
    assert "65x65_100" in capsys.readouterr().out


@pytest.mark.parametrize("solver", ["ecbs", "cbs"])
def test_solve_writes_a_valid_solution(cases_dir, tmp_path, capsys, solver):
    out = tmp_path / "sol.json"
    map_path, scen_path = cases_dir / "case_0000.map", cases_dir / "case_0000.scen"
    assert main(["solve", "--map", str(map_path), "--scen", str(scen_path), "--agents", "10",
                 "--solver", solver, "--out", str(out)]) == 0
    assert f"solved 10 agents with {solver}" in capsys.readouterr().out
    solution = read_solution(out)
    case = load_case(map_path, scen_path, 10)
    assert solution["solver"] == solver and solution["map"] == "case_0000.map"
    assert first_violation(case.gmap, solution["paths"], case.starts, case.goals) is None


def test_solve_accepts_a_start_on_another_agents_goal(tmp_path):
    (tmp_path / "m.map").write_text("type octile\nheight 2\nwidth 3\nmap\n...\n...\n")
    (tmp_path / "s.scen").write_text(_scen(((0, 0), (1, 0)), ((1, 0), (2, 1)), size=(3, 2)))
    assert main(["solve", "--map", str(tmp_path / "m.map"),
                 "--scen", str(tmp_path / "s.scen")]) == 0


def test_unsolved_exits_1_with_the_reason(tmp_path, capsys):
    (tmp_path / "m.map").write_text(CORRIDOR_MAP)
    (tmp_path / "s.scen").write_text(_scen(((0, 0), (4, 0)), ((4, 0), (0, 0))))
    assert main(["solve", "--map", str(tmp_path / "m.map"), "--scen", str(tmp_path / "s.scen"),
                 "--node-limit", "20"]) == 1
    assert "no solution (node_limit)" in capsys.readouterr().err


BAD_SOLVES = {
    "malformed map": ("type octile\nheight 1\nwidth 5\nmap\n..?..\n",
                      _scen(((0, 0), (4, 0))), "unknown map character"),
    "start on an obstacle": ("type octile\nheight 1\nwidth 5\nmap\n.@...\n",
                             _scen(((1, 0), (4, 0))), "on an obstacle"),
    "duplicate starts": (CORRIDOR_MAP, _scen(((0, 0), (4, 0)), ((0, 0), (3, 0))),
                         "duplicate starts"),
    "duplicate goals": (CORRIDOR_MAP, _scen(((0, 0), (4, 0)), ((1, 0), (4, 0))),
                        "duplicate goals"),
    "unreachable goal": ("type octile\nheight 1\nwidth 5\nmap\n..@..\n",
                         _scen(((0, 0), (4, 0))), "unreachable"),
    "more agents than free cells": ("type octile\nheight 1\nwidth 5\nmap\n@@@..\n",
                                    _scen(((3, 0), (4, 0)), ((4, 0), (3, 0)), ((3, 0), (4, 0))),
                                    "only 2"),
    "off the map": (CORRIDOR_MAP, _scen(((7, 0), (4, 0))), "off the"),
    "wrong map size": (CORRIDOR_MAP, _scen(((0, 0), (4, 0)), size=(6, 1)), "6x1 map"),
    "malformed scen": (CORRIDOR_MAP, "version 1\n0\tm.map\t5\n", "9 tab-separated"),
}


@pytest.mark.parametrize("name", sorted(BAD_SOLVES))
def test_bad_solve_input_is_one_line_and_exit_2(tmp_path, capsys, name):
    map_text, scen_text, message = BAD_SOLVES[name]
    (tmp_path / "m.map").write_text(map_text)
    (tmp_path / "s.scen").write_text(scen_text)
    err = _error(capsys, ["solve", "--map", str(tmp_path / "m.map"),
                          "--scen", str(tmp_path / "s.scen")])
    assert message in err


@pytest.mark.parametrize("extra, message", [
    (["--agents", "11"], "holds 10 agents, 11 asked for"),
    (["--agents", "0"], "--agents must be positive"),
    (["--w", "0.9"], "--w must be at least 1"),
    (["--time-limit", "0"], "--time-limit must be positive"),
    (["--out", "/nonexistent/dir/sol.json"], "does not exist"),
])
def test_bad_solve_options(cases_dir, capsys, extra, message):
    argv = ["solve", "--map", str(cases_dir / "case_0000.map"),
            "--scen", str(cases_dir / "case_0000.scen"), *extra]
    assert message in _error(capsys, argv)


def test_missing_files(cases_dir, tmp_path, capsys):
    assert "file not found" in _error(capsys, [
        "solve", "--map", str(tmp_path / "none.map"), "--scen", str(cases_dir / "x.scen")])
    assert "--scen: file not found" in _error(capsys, [
        "solve", "--map", str(cases_dir / "case_0000.map"), "--scen", str(tmp_path / "x")])


@pytest.mark.parametrize("argv, message", [
    (["--preset", "30x30_5", "--out", "x"], "unknown preset '30x30_5'"),
    (["--preset", "20x20_10", "--count", "0", "--out", "x"], "--count must be positive"),
    (["--preset", "20x20_10"], "required"),
])
def test_bad_cases_input(capsys, argv, message):
    assert message in _error(capsys, ["cases", *argv])
