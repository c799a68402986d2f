"""Lifelong episodes: task files followed in order, seeded task streams, throughput."""

import json

import numpy as np
import pytest

from gatgs_ros.core.cases import Case
from gatgs_ros.presets import generate_cases
from gatgs_ros.core.grid import GridMap
from gatgs_ros.core.pibt import Priorities
from gatgs_ros.core.tasks import TaskError, read_task_file, task_list, task_stream
from gatgs_ros.policy.api import Policy
from gatgs_ros.policy.simulator import simulate_lifelong
from gatgs_ros.settings import sim_settings

SIM = sim_settings()


def _open_case():
    grid = np.zeros((6, 6), dtype=np.uint8)
    grid[2, 1:5] = 1
    gmap = GridMap(grid)
    return Case(gmap, ((0, 0), (5, 5)), ((0, 5), (5, 0)), name="open")


def _replayed(paths, goal_lists):
    """Walk each path and tick off its goals in order: [row, col, step] per goal reached."""
    out = []
    for path, goals in zip(paths, goal_lists):
        k, hits = 0, []
        for t, cell in enumerate(path):
            while k < len(goals) and tuple(cell) == tuple(goals[k]):
                hits.append([cell[0], cell[1], t])
                k += 1
        out.append(hits)
    return out


@pytest.mark.parametrize("policy", [None, "gat_gs"])
def test_a_task_file_is_followed_in_order(policy):
    case = _open_case()
    goals = [[[0, 5], [5, 5], [0, 0]], [[5, 0], [3, 3], [0, 2], [5, 0]]]
    tasks = task_list({"goals": goals}, case.gmap, case.starts)
    pol = None if policy is None else Policy.untrained(policy, seed=1, gain=8.0)
    res = simulate_lifelong(case, pol, tasks, horizon=80, settings=SIM)
    if policy is None:  # PIBT brings both robots through all their goals
        assert res.success
        assert [[r[:2] for r in own] for own in res.reached] == goals
    assert res.reached == _replayed(res.paths, goals)
    assert res.throughput == sum(len(r) for r in res.reached) / 80
    assert res.steps == 80 and len(res.paths[0]) == 81


def test_a_robot_past_its_last_goal_yields():
    """Robot 0 has one goal on robot 1's way; done, it steps aside and comes back."""
    grid = np.ones((3, 5), dtype=np.uint8)
    grid[1, :] = 0
    grid[0, 2] = 0
    gmap = GridMap(grid)
    case = Case(gmap, ((1, 2), (1, 0)), ((1, 2), (1, 4)))
    tasks = task_list({"goals": [[[1, 2]], [[1, 4]]]}, gmap, case.starts)
    res = simulate_lifelong(case, None, tasks, horizon=12, settings=SIM)
    assert res.success and res.reached[0] == [[1, 2, 0]]
    assert res.reached[1][0][:2] == [1, 4]
    assert res.paths[0][-1] == (1, 2)


def test_task_streams_are_seeded_per_robot_and_goal_number():
    case = generate_cases("20x20_10", 1, 0)[0]
    stream = task_stream(case.gmap, case.starts, case.goals, seed=3)
    assert stream.first_goals() == list(case.goals)
    free = set(case.gmap.free_cells())
    draws = [stream.next_goal(0, k, case.goals[0]) for k in range(1, 400)]
    assert all(d in free and d != case.goals[0] for d in draws)
    assert len(set(draws)) > 150  # spread over the map, not a few cells
    # the same (seed, robot, number) gives the same goal, another seed another stream
    assert draws == [stream.next_goal(0, k, case.goals[0]) for k in range(1, 400)]
    other = task_stream(case.gmap, case.starts, case.goals, seed=4)
    assert draws != [other.next_goal(0, k, case.goals[0]) for k in range(1, 400)]
    # an episode's goals do not depend on how long it runs
    short = simulate_lifelong(case, None, stream, horizon=40, settings=SIM)
    long = simulate_lifelong(case, None, stream, horizon=80, settings=SIM)
    for a, b in zip(short.reached, long.reached):
        assert b[:len(a)] == a
    assert long.throughput > 0


def test_bad_task_files_name_the_fault(tmp_path):
    case = _open_case()
    bad = {
        "nothing": ({}, "one key"),
        "count": ({"goals": [[[0, 5]]]}, "one list per robot"),
        "cell": ({"goals": [[[0, 5]], [["a", 1]]]}, "robot 1 goal 0: expected"),
        "off": ({"goals": [[[0, 5]], [[9, 9]]]}, "off the 6x6 map"),
        "wall": ({"goals": [[[2, 2]], [[0, 0]]]}, "is an obstacle"),
        "empty": ({"goals": [[], [[0, 0]]]}, "non-empty list"),
    }
    for name, (data, message) in bad.items():
        with pytest.raises(TaskError, match=message):
            task_list(data, case.gmap, case.starts, name)
    path = tmp_path / "tasks.json"
    path.write_text("{not json")
    with pytest.raises(TaskError, match="not JSON"):
        read_task_file(path, case.gmap, case.starts)
    path.write_text(json.dumps({"goals": [[[0, 5]], [[5, 0]]]}))
    assert read_task_file(path, case.gmap, case.starts).first_goals() == [(0, 5), (5, 0)]


def test_an_unreachable_goal_is_refused():
    grid = np.zeros((3, 3), dtype=np.uint8)
    grid[:, 1] = 1
    gmap = GridMap(grid)
    with pytest.raises(TaskError, match="cannot be reached"):
        task_list({"goals": [[[0, 2]]]}, gmap, [(0, 0)])


def test_a_new_goal_restarts_a_robot_at_the_lowest_priority():
    prio = Priorities([3, 5, 1])
    for _ in range(4):
        prio.update([False, False, False])
    prio.restart(1, 9)
    prio.update([False, False, False])
    assert prio.order() == [0, 2, 1]


def _cases(tmp_path):
    from gatgs_ros.cli.main import main

    folder = tmp_path / "cases"
    assert main(["cases", "--preset", "20x20_10", "--count", "1", "--seed", "4",
                 "--out", str(folder)]) == 0
    return folder


def test_eval_lifelong_follows_a_task_file_and_prints_throughput(tmp_path, capsys):
    from gatgs_ros.cli.main import main
    from gatgs_ros.core.movingai import load_case

    folder = _cases(tmp_path)
    case = load_case(folder / "case_0000.map", folder / "case_0000.scen")
    goals = [[list(g), list(s)] for s, g in zip(case.starts, case.goals)]  # there and back
    tasks = tmp_path / "tasks.json"
    tasks.write_text(json.dumps({"goals": goals}))
    out = tmp_path / "records.jsonl"
    assert main(["eval", "--cases", str(folder), "--variants", "gat_gs,pibt", "--untrained",
                 "--lifelong", "--horizon", "90", "--tasks", str(tasks), "--out", str(out),
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "lifelong: horizon 90 steps, task file" in printed and "goals/step" in printed
    assert "x pibt's throughput" in printed
    records = {r["variant"]: r for r in map(json.loads, out.read_text().splitlines())}
    pibt = records["pibt"]
    assert pibt["success"] and [[g[:2] for g in own] for own in pibt["reached"]] == goals
    assert pibt["reached"] == _replayed(pibt["paths"], goals)
    assert pibt["throughput"] == pytest.approx(2 * case.num_agents / 90)


@pytest.mark.parametrize("argv, message", [
    (["--lifelong"], "--lifelong needs --horizon"),
    (["--task-seed", "3"], "--task-seed needs --lifelong"),
    (["--lifelong", "--horizon", "9", "--tasks", "nope.json"], "no such file"),
    (["--lifelong", "--horizon", "9", "--tasks", "BAD", "--task-seed", "1"],
     "exclude each other"),
    (["--lifelong", "--horizon", "9", "--tasks", "BAD"], "is an obstacle"),
])
def test_eval_lifelong_refuses_bad_input_in_one_line(tmp_path, capsys, argv, message):
    from gatgs_ros.cli.main import main
    from gatgs_ros.core.movingai import read_map

    folder = _cases(tmp_path)
    gmap = read_map(folder / "case_0000.map")
    wall = next((r, c) for r in range(gmap.height) for c in range(gmap.width)
                if not gmap.is_free((r, c)))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"goals": [[list(wall)]] * 10}))
    argv = [str(bad) if a == "BAD" else a for a in argv]
    capsys.readouterr()
    assert main(["eval", "--cases", str(folder), "--variants", "pibt", "--no-progress"]
                + argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_goal_problem_names_why_a_goal_cannot_be_taken():
    from gatgs_ros.core.tasks import goal_problem

    grid = np.zeros((4, 4), dtype=np.uint8)
    grid[:, 2] = 1  # two regions: columns 0-1 and column 3
    gmap = GridMap(grid)
    reserved = {(0, 0): 1}
    assert goal_problem(gmap, 0, (3, 1), (0, 1), reserved) is None
    assert goal_problem(gmap, 1, (0, 0), (0, 1), reserved) is None  # its own goal
    assert "robot 1's goal" in goal_problem(gmap, 0, (0, 0), (0, 1), reserved)
    assert "is an obstacle" in goal_problem(gmap, 0, (1, 2), (0, 1), reserved)
    assert "off the 4x4 map" in goal_problem(gmap, 0, (4, 0), (0, 1), reserved)
    assert "cannot be reached" in goal_problem(gmap, 0, (0, 3), (0, 1), reserved)
