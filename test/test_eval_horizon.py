"""``gatgs eval --horizon N --no-expert`` on MovingAI files whose starts lie on others' goals.

Benchmark instances are scored the way MAPF benchmarks score them: every episode runs
at most N steps and its sum of costs is set over the sum of the robots' shortest-path
lengths, which this test recomputes with its own breadth-first search on the map text.
"""

import json
from collections import deque

import pytest

from gatgs_ros.cli.main import EXIT_OK, main
from gatgs_ros.core.cases import InvalidCaseError
from gatgs_ros.core.movingai import load_case

HORIZON = 60


def _grid(map_path):
    """The map's rows as strings ('.' free), read from the MovingAI text itself."""
    lines = map_path.read_text().splitlines()
    return lines[lines.index("map") + 1:]


def _bfs_length(rows, start, goal):
    """Steps of a shortest 4-connected path from start to goal over '.' cells."""
    seen, queue = {start: 0}, deque([start])
    while queue:
        r, c = queue.popleft()
        if (r, c) == goal:
            return seen[(r, c)]
        for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if (0 <= nr < len(rows) and 0 <= nc < len(rows[0]) and rows[nr][nc] == "."
                    and (nr, nc) not in seen):
                seen[(nr, nc)] = seen[(r, c)] + 1
                queue.append((nr, nc))
    raise AssertionError(f"{goal} unreachable from {start}")


def _start_on_a_goal(cases):
    """Move agent 1's start onto agent 0's goal (legal in MovingAI scenarios)."""
    scen = cases / "case_0000.scen"
    head, *entries = scen.read_text().splitlines()
    rows = [line.split("\t") for line in entries]
    rows[1][4:6] = rows[0][6:8]
    scen.write_text("\n".join([head] + ["\t".join(r) for r in rows]) + "\n")
    return [((int(r[5]), int(r[4])), (int(r[7]), int(r[6]))) for r in rows]


@pytest.fixture()
def cases(tmp_path):
    folder = tmp_path / "cases"
    assert main(["cases", "--preset", "20x20_10", "--count", "2", "--seed", "3",
                 "--out", str(folder)]) == EXIT_OK
    return folder


def test_horizon_without_expert_scores_soc_over_the_distance_bound(cases, tmp_path, capsys):
    agents = _start_on_a_goal(cases)
    with pytest.raises(InvalidCaseError, match="goal"):
        # the paper's rule for generated cases is kept where it is asked for
        load_case(cases / "case_0000.map", cases / "case_0000.scen")
    out = tmp_path / "records.jsonl"
    assert main(["eval", "--cases", str(cases), "--variants", "pibt", "--horizon", str(HORIZON),
                 "--no-expert", "--out", str(out), "--no-progress"]) == EXIT_OK
    printed = capsys.readouterr().out
    assert f"no expert: horizon {HORIZON} steps" in printed and "SoC/LB" in printed
    records = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(records) == 2
    rows = _grid(cases / "case_0000.map")
    bound = sum(_bfs_length(rows, s, g) for s, g in agents)
    first = records[0]
    assert first["time_limit"] == HORIZON and first["steps"] <= HORIZON
    assert first["flowtime_variation"] is None and first["expert_makespan"] is None
    assert first["soc_lower_bound"] == bound
    # PIBT brings ten robots home on a 20x20 map well within 60 steps
    assert all(r["success"] for r in records)
    assert first["soc_ratio"] == pytest.approx(first["flowtime"] / bound)
    assert first["soc_ratio"] >= 1.0


def test_horizon_must_be_positive(cases, capsys):
    assert main(["eval", "--cases", str(cases), "--variants", "pibt", "--horizon", "0",
                 "--no-progress"]) == 2
    assert "--horizon must be positive" in capsys.readouterr().err
