"""The in-process simulator: validity, determinism, limits, communication counts."""

import json

import numpy as np
import pytest
import torch

from gatgs_ros.core.cases import Case
from gatgs_ros.core.episode_result import EpisodeResult
from gatgs_ros.presets import generate_cases
from gatgs_ros.core.grid import GridMap
from gatgs_ros.core.validate import first_violation
from gatgs_ros.policy.api import AgentBrain, Policy
from gatgs_ros.core.reference import ExpertReference, expert_reference
from gatgs_ros.policy.simulator import simulate
from gatgs_ros.settings import load_variant, sim_settings

torch.set_num_threads(1)


SIM = sim_settings()


def _sim(shield):
    return SIM.with_shielding({"shield": shield})


def _bfs_distance(gmap, start, goal):
    """Shortest 4-connected path length over free cells (a BFS of its own)."""
    grid = gmap.grid
    frontier, seen, steps = [tuple(start)], {tuple(start)}, 0
    while frontier:
        if tuple(goal) in frontier:
            return steps
        nxt = []
        for r, c in frontier:
            for cell in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
                if (0 <= cell[0] < grid.shape[0] and 0 <= cell[1] < grid.shape[1]
                        and not grid[cell] and cell not in seen):
                    seen.add(cell)
                    nxt.append(cell)
        frontier, steps = nxt, steps + 1
    raise AssertionError(f"{goal} unreachable from {start}")


def _replay_with_brains(case, policy, paths, steps):
    """Step one AgentBrain per robot through the recorded cells; count features received."""
    hr, hc = (f // 2 for f in policy.variant.fov)
    brains = [AgentBrain(policy, case.gmap, g, i) for i, g in enumerate(case.goals)]
    transfers, modes = [], []
    for t in range(steps):
        cells = [p[t] for p in paths]
        requests = []
        for i, (brain, (r, c)) in enumerate(zip(brains, cells)):
            seen = [(j, rj - r, cj - c) for j, (rj, cj) in enumerate(cells)
                    if j != i and abs(rj - r) <= hr and abs(cj - c) <= hc]
            requests.append(brain.think((r, c), seen))
        received = []
        for brain, asked in zip(brains, requests):
            replies = {j: brains[j].feature_array for j in asked}
            brain.decide(replies)
            received.append(len(replies))
        transfers.append(received)
        modes.append([b.mode for b in brains])
    return transfers, modes


def test_episode_is_valid_and_deterministic():
    """Check two runs give identical results and valid, goal-keeping trajectories (idle)."""
    case = generate_cases("20x20_10", 1, 4)[0]
    policy = Policy.untrained("gat_gs", seed=3, gain=8.0)
    first = simulate(case, policy, time_limit=60, settings=_sim("idle"))
    again = simulate(case, Policy.untrained("gat_gs", seed=3, gain=8.0), time_limit=60,
                     settings=_sim("idle"))
    a, b = first.to_dict(asked=True), again.to_dict(asked=True)
    a.pop("wall_time"), b.pop("wall_time")
    assert a == b
    assert first_violation(case.gmap, first.paths, case.starts) is None
    for path, goal in zip(first.paths, case.goals):  # once at the goal, stays there
        if goal in path:
            assert all(c == goal for c in path[path.index(goal):])
    assert len(first.modes) == first.steps == len(first.transfers)
    assert any("expert" in step for step in first.modes)
    # c_f counted apart: one robot per brain (as the ROS agents run), replaying the cells
    transfers, modes = _replay_with_brains(case, policy, first.paths, first.steps)
    assert modes == first.modes and transfers == first.transfers
    assert first.comm_frequency == sum(map(sum, transfers)) > 0
    line = json.loads(first.to_json())
    assert line["variant"] == "gat_gs" and "asked" not in line


def test_gnn_counts_one_transfer_per_round():
    """Check the GNN's transfers are taps x |neighbours| per agent and step."""
    case = generate_cases("20x20_10", 1, 1)[0]
    res = simulate(case, Policy.untrained("gnn", seed=0), time_limit=20, settings=SIM)
    for step_t, step_r in zip(res.transfers, res.asked):
        assert step_t == [3 * len(r) for r in step_r]
    assert res.comm_frequency > 0


def test_time_limit_from_expert_and_fallback():
    """Check the limit is 3 x the expert makespan, or 3 x the longest distance without one."""
    case = generate_cases("20x20_10", 1, 2)[0]
    expert = expert_reference(case, SIM.expert)
    assert expert.makespan is not None and expert.flowtime is not None
    res = simulate(case, Policy.untrained("gat_g", seed=0), expert=expert, settings=SIM)
    assert res.time_limit == 3 * expert.makespan and res.time_limit_source == "expert"
    # without an expert solution: fallback_factor x the longest start-goal distance
    longest = max(_bfs_distance(case.gmap, s, g) for s, g in zip(case.starts, case.goals))
    for factor in (3.0, 1.5):
        cfg = sim_settings({"fallback_factor": factor})
        res = simulate(case, Policy.untrained("gat_g", seed=0),
                       expert=ExpertReference(None, None, "time_limit"), settings=cfg)
        assert res.time_limit == int(factor * longest) and res.time_limit_source == "lower_bound"
        assert res.steps == res.time_limit or res.success
        assert res.flowtime_variation is None and res.expert_makespan is None


def test_trivial_case_succeeds_with_zero_cost():
    """Check agents starting on their goals finish at once (f_v 0)."""
    gmap = GridMap(np.zeros((6, 6), dtype=np.uint8))
    case = Case(gmap, ((0, 0), (5, 5)), ((0, 0), (5, 5)), name="trivial")
    res = simulate(case, Policy.untrained("gat_gs", seed=0),
                   expert=ExpertReference(0, 0, "solved"), settings=SIM)
    assert res.success and res.steps == 0 and res.makespan == 0
    assert res.flowtime_variation == 0.0


def test_expert_path_following_can_solve():
    """Check the A* switch alone brings a lone agent home (delta 0: always expert)."""
    gmap = GridMap(np.zeros((8, 8), dtype=np.uint8))
    case = Case(gmap, ((0, 0),), ((7, 6),), name="lone")
    v = load_variant("gat_gs", {"switching": {"delta": 0, "eta": 100}})
    res = simulate(case, Policy.untrained(v, seed=0), time_limit=40, settings=SIM)
    assert res.success and res.makespan == 13


def test_a_result_carries_its_case_and_reads_back_as_it_was():
    """Check the JSON holds the case as data and ``from_json`` gives the same result."""
    case = generate_cases("20x20_10", 1, 2)[0]
    res = simulate(case, Policy.untrained("gat_gs", seed=1, gain=8.0), time_limit=15,
                   settings=_sim("pibt"))
    line = json.loads(res.to_json())
    assert [[int(ch == "@") for ch in row] for row in line["map"]] == \
        [[int(v) for v in row] for row in case.gmap.grid]
    assert line["starts"] == [list(c) for c in case.starts]
    assert line["goals"] == [list(c) for c in case.goals]
    assert line["transfers_per_agent"] == [sum(step[i] for step in res.transfers)
                                           for i in range(case.num_agents)]
    assert EpisodeResult.from_json(res.to_json(asked=True)) == res
    books = dict(line, requests={"sent": 3}, lost_robots=[])  # a runtime's extra keys
    back = EpisodeResult.from_dict(books)
    assert back.runtime == {"requests": {"sent": 3}, "lost_robots": []}
    assert back.to_dict() == books
    with pytest.raises(ValueError, match="not an episode result: no paths"):
        EpisodeResult.from_dict({k: v for k, v in line.items() if k != "paths"})
