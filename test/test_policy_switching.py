"""Strategy switching (section 4.7): trigger at the delta+1-th visit, hand back after eta."""

import numpy as np
import torch

from gatgs_ros.core.grid import RIGHT, GridMap
from gatgs_ros.policy.api import AgentBrain, Policy
from gatgs_ros.policy.switching import EXPERT, LEARNED, StrategySwitch

torch.set_num_threads(1)


def test_trigger_on_the_delta_plus_first_visit():
    """Check an agent pacing between two cells switches on its fifth visit of one (delta 4)."""
    sw = StrategySwitch((5, 5), delta=4, eta=3, half_fov=(3, 3))
    modes = [sw.begin_step(cell, at_goal=False) for cell in [(2, 2), (2, 3)] * 4]
    assert modes == [LEARNED] * 8
    assert sw.visits[2, 2] == 4 and sw.visits[2, 3] == 4
    assert sw.begin_step((2, 2), at_goal=False) == EXPERT
    assert sw.anchor == (2, 2) and sw.switches == 1
    assert not sw.visits.any()  # cleared at the switch


def test_hand_back_after_eta_expert_steps():
    """Check control returns after eta expert decisions and counting starts afresh."""
    sw = StrategySwitch((9, 9), delta=1, eta=2, half_fov=(3, 3))
    assert sw.begin_step((4, 4), False) == LEARNED
    assert sw.begin_step((4, 4), False) == EXPERT
    path = [(4, 4), (4, 5), (4, 6)]
    assert sw.expert_action(path) == RIGHT
    assert sw.begin_step((4, 5), False) == EXPERT
    assert sw.expert_action(path[1:]) == RIGHT
    assert sw.begin_step((4, 6), False) == LEARNED  # eta = 2 expert steps taken
    assert sw.visits[4, 6] == 1 and sw.visits.sum() == 1
    assert sw.begin_step((4, 6), False) == EXPERT  # delta = 1: second visit


def test_hand_back_at_the_fov_boundary():
    """Check expert mode ends on the boundary of the trigger point's FOV before eta."""
    sw = StrategySwitch((9, 9), delta=2, eta=10, half_fov=(1, 1))
    assert [sw.begin_step((4, 4), False) for _ in range(3)] == [LEARNED, LEARNED, EXPERT]
    sw.expert_action([(4, 4), (4, 5)])
    assert sw.begin_step((4, 5), False) == LEARNED  # one cell away = the 3x3 boundary


def test_blocked_expert_still_hands_back():
    """Check shielded (staying) expert steps count, so expert mode always ends."""
    sw = StrategySwitch((9, 9), delta=1, eta=3, half_fov=(3, 3))
    assert sw.begin_step((4, 4), False) == LEARNED
    assert sw.begin_step((4, 4), False) == EXPERT
    modes = []
    for _ in range(3):
        sw.expert_action([(4, 4), (4, 5)])  # shielded: the agent stays in (4, 4)
        modes.append(sw.begin_step((4, 4), False))
    assert modes == [EXPERT, EXPERT, LEARNED]


def test_at_goal_and_disabled_never_switch():
    """Check an agent at its goal, or with switching off, stays learned."""
    sw = StrategySwitch((5, 5), delta=0, eta=3, half_fov=(3, 3))
    assert all(sw.begin_step((1, 1), at_goal=True) == LEARNED for _ in range(10))
    off = StrategySwitch((5, 5), delta=0, eta=3, half_fov=(3, 3), enabled=False)
    assert all(off.begin_step((1, 1), at_goal=False) == LEARNED for _ in range(10))


def test_brain_follows_static_path_in_expert_mode():
    """Check a trapped brain walks its A* path in expert mode, with no communication."""
    gmap = GridMap(np.zeros((10, 10), dtype=np.uint8))
    brain = AgentBrain(Policy.untrained("gat_g", seed=0), gmap, (2, 8), 0)
    for _ in range(4):
        brain.think((2, 2), [(1, 0, 1)])
        brain.decide({1: np.zeros(64, dtype=np.float32)})
    assert brain.think((2, 2), [(1, 0, 1)]) == ()  # fifth visit: expert, no requests
    assert brain.mode == EXPERT
    assert brain.decide({}) == RIGHT
    # without the switch the net decides every step, however often the cell is visited
    policy = Policy.untrained("gat_gs_nos", seed=0)
    nos = AgentBrain(policy, gmap, (2, 8), 0)
    for _ in range(8):
        nos.think((2, 2), [])
        assert nos.mode == LEARNED and nos.deciding
        action = nos.decide({})
        with torch.no_grad():
            logits = policy.net(torch.from_numpy(nos.obs[None]).float(),
                                torch.full((1, 1), -1))
        assert nos.logits is not None and action == int(logits.argmax())
    assert nos.switch.switches == 0 and not nos.switch.visits.any()
