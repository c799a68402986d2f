"""Goals sent at run time: grid_sim's serve mode and its /robot_<i>/navigate actions.

A real fleet (grid_sim plus one agent process) on a small open case; goals go in
through :class:`gatgs_ros.fleet.FleetClient`, the rclpy action client that
``ros2 action send_goal`` also is.  The robots run the shipped GAT-GS under CS-PIBT.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros
rclpy = pytest.importorskip("rclpy")
sys.path.insert(0, str(Path(__file__).resolve().parent))

from ros_support import CALM_AGENT, CALM_STEP_DEADLINE_S, REPO, Fleet  # noqa: E402

from gatgs_ros.core.cases import Case  # noqa: E402
from gatgs_ros.core.grid import GridMap  # noqa: E402
from gatgs_ros.core.movingai import write_map, write_scen  # noqa: E402

MODEL = REPO / "models" / "gat_gs.pt"


@pytest.fixture()
def serving(tmp_path):
    """A serving fleet of three robots on an 8x8 map with a wall; yields (fleet, case)."""
    grid = np.zeros((8, 8), dtype=np.uint8)
    grid[3, 1:7] = 1
    gmap = GridMap(grid)
    case = Case(gmap, ((0, 0), (7, 7), (0, 7)), ((7, 0), (0, 6), (7, 6)), name="open")
    map_path, scen_path = tmp_path / "open.map", tmp_path / "open.scen"
    write_map(gmap, map_path)
    write_scen(case, scen_path, map_path.name)
    with Fleet(tmp_path / "run", {"map": map_path, "scen": scen_path},
               {"serve": True, "shield": "pibt", "step_deadline_s": CALM_STEP_DEADLINE_S,
                "step_period_s": 0.02},
               {"variant": "gat_gs", "model": MODEL, **CALM_AGENT}) as fleet:
        fleet.start_sim()
        fleet.start_agents([0, 1, 2])
        yield fleet, case


@pytest.mark.timeout(300)
def test_goals_sent_over_the_action_are_reached_refused_and_cancelled(serving):
    from gatgs_ros.fleet import FleetClient

    fleet, case = serving
    feedback = []
    with FleetClient(server_timeout_s=120.0) as client:
        # a goal on an obstacle, off the map, or on another robot's goal: refused, with why
        wall = client.result(client.navigate(0, (3, 3)), timeout_s=60)
        assert wall.status == "aborted" and not wall.reached
        assert "is an obstacle" in wall.message
        off = client.result(client.navigate(1, (9, 2)), timeout_s=60)
        assert "off the 8x8 map" in off.message
        # two goals at once, one each: both reached, feedback every step
        results = client.go({0: (7, 0), 1: (0, 1)}, timeout_s=200,
                            feedback=lambda robot, msg: feedback.append((robot, msg)))
        assert all(r.reached and r.status == "succeeded" for r in results.values()), results
        assert results[0].steps >= 7 and results[1].steps >= 8  # their shortest paths
        ours = [m for robot, m in feedback if robot == 0]
        assert len(ours) >= results[0].steps
        steps = [m.step for m in ours]
        assert steps == sorted(steps) and len(set(steps)) == len(steps)  # one per step
        assert ours[-1].distance <= 1 and ours[0].distance >= 6
        # a goal on a cell robot 0 is heading to is refused for robot 2
        far = client.navigate(0, (7, 7))
        taken = client.result(client.navigate(2, (7, 7)), timeout_s=60)
        assert taken.status == "aborted" and "robot 0's goal" in taken.message
        # a cancelled goal ends CANCELED and the robot stays where it was
        client.cancel(far)
        cancelled = client.result(far, timeout_s=60)
        assert cancelled.status == "canceled" and not cancelled.reached
    fleet.sim.stop()
    result = fleet.result()
    assert result["serve"] and result["exit_code"] == 0
    nav = result["navigate"]
    assert nav["reached"] == 2 and nav["refused"] == 3 and nav["cancelled"] == 1
    end = result["paths"][1][-1]
    assert tuple(end) == (0, 1)  # robot 1 stays at its reached goal
    assert sum(result["rejected"]["by_reason"].values()) == 0
