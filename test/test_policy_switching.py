"""Strategy switching (section 4.7): trigger at the delta+1-th visit, hand back after eta."""

from collections import deque

import numpy as np
import pytest
import torch

from gatgs_ros.core.astar import DistanceCache, detour_path
from gatgs_ros.core.grid import RIGHT, GridMap
from gatgs_ros.policy.api import AgentBrain, Policy
from gatgs_ros.policy.switching import EXPERT, LEARNED, StrategySwitch
from gatgs_ros.settings import load_variant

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


def _steps_around(grid, start, goal, blocked):
    """Fewest moves from ``start`` to ``goal`` on ``grid`` with ``blocked`` cells as obstacles."""
    seen, frontier = {start: 0}, deque([start])
    while frontier:
        r, c = cell = frontier.popleft()
        if cell == goal:
            return seen[cell]
        for nxt in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if 0 <= nxt[0] < grid.shape[0] and 0 <= nxt[1] < grid.shape[1] \
                    and not grid[nxt] and nxt not in blocked and nxt not in seen:
                seen[nxt] = seen[cell] + 1
                frontier.append(nxt)
    return None


def _expert_brain(variant, gmap, start, goal, seen):
    """A brain trapped at ``start`` (five visits), now in expert mode, seeing ``seen``."""
    brain = AgentBrain(Policy.untrained(variant, seed=0), gmap, goal, 0)
    for _ in range(4):
        brain.think(start, seen)
        brain.decide({j: np.zeros(64, dtype=np.float32) for j in brain.requests})
    brain.think(start, seen)
    assert brain.mode == EXPERT
    return brain


def test_detour_route_walks_around_the_robot_it_sees():
    """Check fov_detour's expert takes a shortest way around a robot on its static path.

    On an open map the robot at (2, 3) blocks the static path from (2, 2) to
    (2, 8); the way around it is 8 moves (one aside, six along, one back), and
    the static route walks into it.
    """
    gmap = GridMap(np.zeros((10, 10), dtype=np.uint8))
    seen = [(1, 0, 1)]
    assert _expert_brain("gat_gs", gmap, (2, 2), (2, 8), seen).decide({}) == RIGHT
    brain = _expert_brain("gat_gs_detour", gmap, (2, 2), (2, 8), seen)
    path = brain.expert_path()
    field = DistanceCache(gmap).field((2, 8))
    assert path[0] == (2, 2) and (2, 3) not in path
    assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 for a, b in zip(path, path[1:]))
    assert len(path) - 1 + field[path[-1]] == _steps_around(gmap.grid, (2, 2), (2, 8),
                                                            {(2, 3)}) == 8
    assert brain.decide({}) != RIGHT
    # seeing nobody, the detour is a shortest path of the static map
    alone = _expert_brain("gat_gs_detour", gmap, (2, 2), (2, 8), [])
    assert len(alone.expert_path()) - 1 + field[alone.expert_path()[-1]] == field[2, 2]


def test_detour_keeps_to_the_fov_and_gives_up_only_when_boxed_in():
    """Check the detour is the cheapest way within the window, and None when boxed in.

    Reference: for every cell of the window, the fewest moves to it inside the
    window around the blocked cells, plus its static distance to the goal.
    """
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(40):
        grid = (rng.random((12, 12)) < 0.25).astype(np.uint8)
        free = list(zip(*np.nonzero(grid == 0)))
        start, goal = (tuple(int(v) for v in free[k]) for k in rng.choice(len(free), 2,
                                                                          replace=False))
        field = DistanceCache(GridMap(grid)).field(goal)
        if field[start] < 0:
            continue
        blocked = {tuple(int(v) for v in free[k]) for k in rng.choice(len(free), 6)} - {start}
        path = detour_path(GridMap(grid), field, start, blocked, (3, 3))
        window = np.ones_like(grid)
        window[max(start[0] - 3, 0):start[0] + 4, max(start[1] - 3, 0):start[1] + 4] = 0
        costs = [moves + field[c] for c in free if tuple(c) != start and field[c] >= 0
                 for moves in [_steps_around(grid | window, start, tuple(c), blocked)]
                 if moves is not None]
        if path is None:
            assert not costs
            continue
        assert path[0] == start and not blocked & set(path) and not any(grid[c] for c in path)
        assert all(abs(c[0] - start[0]) <= 3 and abs(c[1] - start[1]) <= 3 for c in path)
        assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 for a, b in zip(path, path[1:]))
        assert len(path) - 1 + field[path[-1]] == min(costs)
        checked += 1
    assert checked > 20
    boxed = GridMap(np.zeros((5, 5), dtype=np.uint8))
    cells = {(1, 2), (3, 2), (2, 1), (2, 3)}
    assert detour_path(boxed, DistanceCache(boxed).field((0, 0)), (2, 2), cells, (3, 3)) is None


def test_an_unknown_route_is_refused():
    """Check switching.route takes only the two routes."""
    with pytest.raises(ValueError, match="route"):
        load_variant("gat_gs", {"switching": {"route": "shortest"}})
    assert load_variant("gat_gs").switching["route"] == "static_path"
    assert load_variant("gat_gs_detour").switching["route"] == "fov_detour"
