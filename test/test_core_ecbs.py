"""ECBS gives valid paths within w of the optimum, from any state, and stops cleanly.

Plain CBS is the independent optimal solver; it is itself checked against a
brute-force search of the joint state space on tiny cases.
"""

import heapq
import itertools
from dataclasses import replace

import numpy as np
import pytest

from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.cases import InvalidCaseError, random_case, random_map
from gatgs_ros.presets import generate_cases
from gatgs_ros.core.cbs import solve_cbs
from gatgs_ros.core.ecbs import solve_ecbs
from gatgs_ros.core.grid import GridMap
from gatgs_ros.core.metrics import flowtime, pad_paths
from gatgs_ros.core.validate import first_violation
from gatgs_ros.settings import expert_settings

ECBS, CBS = expert_settings().ecbs, expert_settings().cbs
W = ECBS.w
# Node limits instead of time limits keep these tests independent of machine speed.
ECBS_NODES, CBS_NODES = 5000, 2000
ECBS_N, CBS_N = replace(ECBS, node_limit=ECBS_NODES), replace(CBS, node_limit=CBS_NODES)
EXACT_N = replace(ECBS_N, w=1.0)


def _grid(*rows):
    return GridMap(np.array([[1 if ch == "#" else 0 for ch in row] for row in rows],
                            dtype=np.uint8))


# One-wide corridor with a single side pocket under its middle.
POCKET = _grid(".....",
               "##.##")
CORRIDOR = _grid(".....")


def small_cases(seed, count, sizes, densities, agents):
    """Random square cases of mixed size, density and agent count."""
    rng = np.random.default_rng(seed)
    cases = []
    while len(cases) < count:
        size = int(rng.choice(sizes))
        gmap = random_map(size, size, float(rng.choice(densities)), rng)
        try:
            cases.append(random_case(gmap, int(rng.integers(agents[0], agents[1] + 1)), rng))
        except InvalidCaseError:
            continue
    return cases


def assert_solution(gmap, starts, goals, result):
    assert result.success and result.reason == "solved", result
    assert first_violation(gmap, result.paths, starts, goals) is None
    assert result.sum_of_costs == flowtime(result.paths, goals)
    assert result.lower_bound <= result.sum_of_costs <= W * result.lower_bound + 1e-9
    for path, goal in zip(result.paths, goals):
        assert path[-1] == tuple(goal)
        assert len(path) == 1 or path[-2] != tuple(goal), "paths end at the arrival step"


def test_swap_through_a_side_pocket():
    starts, goals = [(0, 0), (0, 4)], [(0, 4), (0, 0)]
    result = solve_ecbs(POCKET, starts, goals, ECBS)
    assert_solution(POCKET, starts, goals, result)
    assert result.sum_of_costs == solve_cbs(POCKET, starts, goals, CBS).sum_of_costs


def test_an_agent_resting_on_its_goal_steps_aside_and_comes_back():
    # Agent 0 already sits on its goal in the corridor; agent 1 must pass it.
    starts, goals = [(0, 2), (0, 0)], [(0, 2), (0, 4)]
    result = solve_ecbs(POCKET, starts, goals, ECBS)
    assert_solution(POCKET, starts, goals, result)
    assert (1, 2) in result.paths[0]
    assert result.sum_of_costs == 7 == solve_cbs(POCKET, starts, goals, CBS).sum_of_costs


def test_agents_already_at_their_goals_cost_nothing():
    starts = [(0, 0), (0, 4)]
    result = solve_ecbs(POCKET, starts, starts, ECBS)
    assert result.paths == [[(0, 0)], [(0, 4)]] and result.sum_of_costs == 0


def test_valid_on_hundreds_of_random_small_cases():
    # Up to 8 agents on 6x6 maps at 20% obstacles: crowded enough that a few
    # cases are hard (or have no solution at all) and end at the node limit.
    cases = small_cases(0, 300, sizes=[6, 8, 10], densities=[0.1, 0.15, 0.2], agents=(2, 8))
    unsolved = 0
    for case in cases:
        result = solve_ecbs(case.gmap, case.starts, case.goals, ECBS_N)
        if result.reason == "node_limit":
            assert result.paths is None and result.expanded == ECBS_NODES
            unsolved += 1
            continue
        assert_solution(case.gmap, case.starts, case.goals, result)
    assert unsolved <= len(cases) // 50


def test_within_w_of_the_optimum():
    cases = small_cases(1, 100, sizes=[5, 6, 7], densities=[0.1, 0.2], agents=(2, 5))
    compared = suboptimal = 0
    for case in cases:
        optimal = solve_cbs(case.gmap, case.starts, case.goals, CBS_N)
        if not optimal.success:
            continue
        assert first_violation(case.gmap, optimal.paths, case.starts, case.goals) is None
        assert optimal.sum_of_costs == flowtime(optimal.paths, case.goals)
        result = solve_ecbs(case.gmap, case.starts, case.goals, ECBS_N)
        assert_solution(case.gmap, case.starts, case.goals, result)
        assert result.lower_bound <= optimal.sum_of_costs <= result.sum_of_costs
        assert result.sum_of_costs <= W * optimal.sum_of_costs + 1e-9
        exact = solve_ecbs(case.gmap, case.starts, case.goals, EXACT_N)
        assert exact.sum_of_costs == optimal.sum_of_costs
        compared += 1
        suboptimal += result.sum_of_costs > optimal.sum_of_costs
    assert compared >= 95
    assert suboptimal >= 1, "w = 1.1 never traded optimality: is this plain CBS?"


def test_w_above_one_expands_fewer_nodes_where_cbs_is_slow():
    """Check ECBS at w expands fewer nodes than at w = 1 where CBS is slow, within the bound.

    Slow: plain CBS needs at least 100 high-level nodes.  Fewer in total and on
    most such cases, and on some a costlier (still bounded) solution: focal
    search trading optimality for speed, which an optimal solver would not show.
    """
    assert W > 1.0
    rows = []
    for case in small_cases(7, 60, sizes=[6, 8], densities=[0.15, 0.2], agents=(4, 8)):
        optimal = solve_cbs(case.gmap, case.starts, case.goals, replace(CBS, node_limit=1000))
        if not optimal.success or optimal.expanded < 100:
            continue  # easy for CBS, or too slow to certify the optimum here
        exact = solve_ecbs(case.gmap, case.starts, case.goals, EXACT_N)
        bounded = solve_ecbs(case.gmap, case.starts, case.goals, ECBS_N)
        assert_solution(case.gmap, case.starts, case.goals, bounded)
        assert exact.sum_of_costs == optimal.sum_of_costs
        assert optimal.sum_of_costs <= bounded.sum_of_costs <= W * optimal.sum_of_costs + 1e-9
        rows.append((exact.expanded, bounded.expanded,
                     bounded.sum_of_costs > optimal.sum_of_costs))
    assert len(rows) >= 5
    assert sum(b for _, b, _ in rows) < 0.75 * sum(e for e, _, _ in rows), rows
    assert sum(b < e for e, b, _ in rows) > len(rows) / 2, rows
    assert any(worse for _, _, worse in rows), rows


def _joint_optimum(gmap, starts, goals):
    """Minimum sum of costs by Dijkstra over joint positions and "has stopped" flags.

    An agent at its goal may stop for good (free); every step costs one per
    agent that has not stopped, so an agent's cost is its arrival step.
    """
    n = len(starts)
    moves = {c: list(gmap.neighbours(c)) + [c] for c in gmap.free_cells()}
    start = (tuple(starts), (False,) * n)
    best, heap = {start: 0}, [(0, start)]
    while heap:
        cost, (pos, done) = heapq.heappop(heap)
        if cost > best[(pos, done)]:
            continue
        if all(done):
            return cost
        successors = []
        for i in range(n):
            if not done[i] and pos[i] == goals[i]:
                successors.append((0, (pos, done[:i] + (True,) + done[i + 1:])))
        options = [[p] if d else moves[p] for p, d in zip(pos, done)]
        for nxt in itertools.product(*options):
            if len(set(nxt)) < n:
                continue
            if any(nxt[i] == pos[j] and nxt[j] == pos[i] and i != j
                   for i in range(n) for j in range(i + 1, n)):
                continue
            successors.append((done.count(False), (nxt, done)))
        for step, state in successors:
            if cost + step < best.get(state, cost + step + 1):
                best[state] = cost + step
                heapq.heappush(heap, (cost + step, state))
    return None


def test_cbs_is_optimal_against_brute_force():
    cases = (small_cases(2, 15, sizes=[3, 4], densities=[0.1, 0.2], agents=(2, 3))
             + small_cases(3, 10, sizes=[4], densities=[0.2], agents=(3, 3)))
    for case in cases:
        expected = _joint_optimum(case.gmap, case.starts, case.goals)
        assert solve_cbs(case.gmap, case.starts, case.goals, CBS).sum_of_costs == expected
    assert _joint_optimum(POCKET, [(0, 2), (0, 0)], [(0, 2), (0, 4)]) == 7


def test_mid_episode_states():
    # Starts on other agents' goals, as a mid-episode state often has.
    gmap = GridMap(np.zeros((3, 3), dtype=np.uint8))
    starts, goals = [(1, 1), (2, 2), (0, 0)], [(0, 0), (1, 1), (2, 2)]
    assert_solution(gmap, starts, goals, solve_ecbs(gmap, starts, goals, ECBS))
    # And states taken from the middle of earlier solutions.
    for case in small_cases(4, 40, sizes=[8, 10], densities=[0.1, 0.2], agents=(3, 8)):
        first = solve_ecbs(case.gmap, case.starts, case.goals, ECBS_N)
        if not first.success:
            continue
        padded = pad_paths(first.paths)
        for t in (1, 3, 6):
            now = [p[min(t, len(p) - 1)] for p in padded]
            remaining = sum(max(len(p) - 1 - t, 0) for p in first.paths)
            result = solve_ecbs(case.gmap, now, case.goals, ECBS_N)
            assert_solution(case.gmap, now, case.goals, result)
            assert result.lower_bound <= remaining


def test_time_limit_is_reported_cleanly():
    # Two agents that must swap in a dead-straight corridor: no solution exists,
    # and nothing in ECBS can prove it, so only the limit stops it.
    result = solve_ecbs(CORRIDOR, [(0, 0), (0, 4)], [(0, 4), (0, 0)], ECBS.within(0.3))
    assert not result.success and result.reason == "time_limit"
    assert result.paths is None and result.sum_of_costs is None
    assert result.lower_bound >= 8
    cbs = solve_cbs(CORRIDOR, [(0, 0), (0, 4)], [(0, 4), (0, 0)], CBS.within(0.3))
    assert (cbs.success, cbs.reason) == (False, "time_limit")


def test_node_limit_is_reported_cleanly():
    result = solve_ecbs(CORRIDOR, [(0, 0), (0, 4)], [(0, 4), (0, 0)], replace(ECBS, node_limit=25))
    assert (result.success, result.reason, result.expanded) == (False, "node_limit", 25)
    cbs = solve_cbs(CORRIDOR, [(0, 0), (0, 4)], [(0, 4), (0, 0)], replace(CBS, node_limit=25))
    assert (cbs.success, cbs.reason) == (False, "node_limit")


def test_unreachable_goal_is_infeasible():
    gmap = _grid("..#..")
    for solve, limits in ((solve_ecbs, ECBS), (solve_cbs, CBS)):
        result = solve(gmap, [(0, 0)], [(0, 4)], limits)
        assert (result.success, result.reason, result.paths) == (False, "infeasible", None)


@pytest.mark.parametrize("starts, goals, message", [
    ([(0, 0), (0, 0)], [(0, 3), (0, 4)], "starts are not distinct"),
    ([(0, 0), (0, 1)], [(0, 4), (0, 4)], "goals are not distinct"),
    ([(1, 0)], [(0, 4)], "not a free cell"),
    ([(0, 9)], [(0, 4)], "not a free cell"),
    ([(0, 0)], [(0, 4), (0, 3)], "1 starts but 2 goals"),
])
def test_input_that_is_not_an_instance(starts, goals, message):
    with pytest.raises(ValueError, match=message):
        solve_ecbs(POCKET, starts, goals, ECBS)


def test_deterministic_and_reuses_a_distance_cache():
    case = generate_cases("20x20_10", 1, seed=5)[0]
    cache = DistanceCache(case.gmap)
    first = solve_ecbs(case.gmap, case.starts, case.goals, ECBS, distance_cache=cache)
    second = solve_ecbs(case.gmap, case.starts, case.goals, ECBS, distance_cache=cache)
    assert first.paths == second.paths
    assert_solution(case.gmap, case.starts, case.goals, first)
    with pytest.raises(ValueError, match="another map"):
        solve_ecbs(POCKET, [(0, 0)], [(0, 4)], ECBS, distance_cache=cache)
