"""Negotiated arbitration over ROS: the robots' own PIBT equals in-process, safe under faults.

Real grid_sim and agent processes (conftest isolates the domain); grid_sim runs
``arbitration:=negotiated``, so it plans nothing and only applies and checks the
moves the agents negotiated.  The in-process run it is compared with is central
PIBT's (the simulator's default), which the in-process negotiation equals
(test_negotiation); nothing asserts on timing.
"""

import signal
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from ros_support import (  # noqa: E402
    CALM_AGENT, CALM_STEP_DEADLINE_S, Fleet, assert_same_as_in_process, in_process,
    same_paths, write_case,
)

LIMIT = 30
NEGOTIATED = {"shield": "pibt", "arbitration": "negotiated", "time_limit": LIMIT,
              "step_deadline_s": CALM_STEP_DEADLINE_S}


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    """A sparse case and a dense one (30 robots on 10x10: one big cluster, pushes, swaps)."""
    out, folder = {}, tmp_path_factory.mktemp("cases")
    for name, h, w, n, seed in (("sparse", 14, 14, 7, 11), ("dense", 10, 10, 30, 5)):
        map_path, scen_path, case = write_case(folder, h, w, n, seed, name)
        out[name] = ({"map": map_path, "scen": scen_path}, case)
    return out


def _expected(case, variant, model):
    from gatgs_ros.policy.simulator import simulate
    from gatgs_ros.settings import sim_settings

    if variant == "pibt":
        return simulate(case, None, time_limit=LIMIT, settings=sim_settings())
    return in_process(case, model, variant, LIMIT, shield="pibt")


@pytest.mark.timeout(400)
@pytest.mark.parametrize("variant", ["gat_gs", "pibt"])
def test_negotiated_ros_run_equals_in_process(variant, cases, model, tmp_path):
    """GAT-GS and the pibt baseline, sparse and dense, the robots in two processes: the
    same trajectories as the in-process simulator's central PIBT, no move refused."""
    for name, (case_args, case) in cases.items():
        expected = _expected(case, variant, model)
        agent = {"variant": variant, "model": "" if variant == "pibt" else model,
                 **CALM_AGENT, "negotiation_timeout_s": 30.0}
        with Fleet(tmp_path / name, case_args, NEGOTIATED, agent) as fleet:
            fleet.start_sim()
            half = case.num_agents // 2
            fleet.start_agents(list(range(half)))
            fleet.start_agents(list(range(half, case.num_agents)))
            code = fleet.wait_sim()
            result = fleet.result()
            try:
                assert result["shield_settings"]["arbitration"] == "negotiated"
                assert_same_as_in_process(result, expected, code)
                negotiation = result["negotiation"]
                assert negotiation["refused_moves"] == 0
                assert negotiation["messages_by_kind"]["hello"] > 0
                if name == "dense":  # priority inheritance happened, over the wire
                    assert negotiation["messages_by_kind"]["request"] > 0
            except AssertionError:
                print(fleet.logs())
                raise


@pytest.mark.timeout(400)
def test_negotiated_fleet_stays_safe_when_robots_die_or_stall(cases, model, tmp_path):
    """A dense fleet: one robot killed, one stopped for a while (it wakes up late, with
    stale messages), one process made slow by stop/continue: the episode ends with a
    result, grid_sim never had to refuse a move, and the trajectories are valid."""
    from gatgs_ros.core.validate import first_violation

    case_args, case = cases["dense"]
    sim = {**NEGOTIATED, "time_limit": 14, "step_deadline_s": 3.0, "log_progress_every": 1}
    agent = {"variant": "pibt", "model": "", "negotiation_timeout_s": 0.3}
    with Fleet(tmp_path, case_args, sim, agent) as fleet:
        grid = fleet.start_sim()
        killed = fleet.start_agents([3], tag="killed")
        stopped = fleet.start_agents([7], tag="stopped")
        slow = fleet.start_agents([11, 12], tag="slow")
        fleet.start_agents([i for i in range(case.num_agents) if i not in (3, 7, 11, 12)])
        assert grid.wait_for(r"step 3:"), fleet.logs()
        killed.kill(signal.SIGKILL)
        stopped.kill(signal.SIGSTOP)
        for _ in range(5):  # slow: half of its time stopped
            slow.kill(signal.SIGSTOP)
            time.sleep(0.3)
            slow.kill(signal.SIGCONT)
            time.sleep(0.3)
        stopped.kill(signal.SIGCONT)
        code = fleet.wait_sim()
        result = fleet.result()
    try:
        assert code in (0, 1) and result["steps"] > 3
        assert result["negotiation"]["refused_moves"] == 0, result["negotiation"]["refused"]
        paths = same_paths(result["paths"])
        assert first_violation(case.gmap, paths, case.starts) is None
        lost = {x["robot"] for x in result["lost_robots"]}
        assert 3 in lost
        print(result["negotiation"], result["lost_robots"], result["steps"])
    except AssertionError:
        print(fleet.logs())
        raise


def test_grid_sim_tells_a_conflict_from_a_late_robot():
    """Refusals grid_sim counts as the negotiation's bugs: two reported robots taking one
    cell, or one entering the cell of a reported robot that stays; not a robot that only
    followed one whose action came too late (it stays: the fault explains the refusal)."""
    import numpy as np

    from gatgs_ros.core.grid import LEFT, RIGHT, STAY, GridMap
    from gatgs_ros.core.shielding import shield
    from gatgs_ros.ros.negotiated_world import conflicting

    gmap = GridMap(np.zeros((3, 4), dtype=np.uint8))
    # 0 and 1 both move into (0, 1): a conflict of two reported moves
    pos, actions = [(0, 0), (0, 2)], [RIGHT, LEFT]
    safe = shield(gmap, pos, actions)
    assert conflicting(pos, actions, safe, [True, True]) == [1]
    # robot 0 follows 1, 1 follows 2, whose action never came (it stays)
    pos, actions = [(1, 1), (1, 2), (1, 3)], [RIGHT, RIGHT, STAY]
    safe = shield(gmap, pos, actions)
    assert safe == [STAY, STAY, STAY]
    assert conflicting(pos, actions, safe, [True, False, False]) == []
    assert conflicting(pos, actions, safe, [True, True, True]) == [1]
