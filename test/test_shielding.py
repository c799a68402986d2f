"""Collision shielding: hand-made conflicts, tie-breaks, and random dense cases."""

import numpy as np
import pytest

from gatgs_ros.core.grid import DOWN, LEFT, RIGHT, STAY, UP, GridMap
from gatgs_ros.core.shielding import apply_actions, shield
from gatgs_ros.core.validate import first_violation


def _open(h=5, w=5):
    return GridMap(np.zeros((h, w), dtype=np.uint8))


def _valid(gmap, before, actions):
    after = apply_actions(before, actions)
    return first_violation(gmap, [[a, b] for a, b in zip(before, after)]) is None


def test_obstacle_and_edge_become_stay():
    """Check moves off the map or into an obstacle stay, free moves pass."""
    grid = np.zeros((3, 3), dtype=np.uint8)
    grid[1, 1] = 1
    gmap = GridMap(grid)
    assert shield(gmap, [(0, 0), (1, 0), (2, 2)], [UP, RIGHT, DOWN]) == [STAY, STAY, STAY]
    assert shield(gmap, [(0, 0)], [RIGHT]) == [RIGHT]


def test_swap_both_stay():
    """Check two agents swapping cells both stay."""
    assert shield(_open(), [(2, 1), (2, 2)], [RIGHT, LEFT]) == [STAY, STAY]


def test_vertex_tie_lowest_id_wins():
    """Check the lowest id moves when two want the same free cell; all_stay stops both."""
    gmap = _open()
    pos = [(2, 3), (2, 1)]
    assert shield(gmap, pos, [LEFT, RIGHT]) == [LEFT, STAY]
    assert shield(gmap, pos, [LEFT, RIGHT], vertex_tie="all_stay") == [STAY, STAY]
    with pytest.raises(ValueError):
        shield(gmap, pos, [LEFT, RIGHT], vertex_tie="coin")


def test_chain_behind_blocked_head_stays():
    """Check a queue whose head is blocked stays entirely, and a free queue follows."""
    grid = np.zeros((1, 5), dtype=np.uint8)
    grid[0, 4] = 1
    gmap = GridMap(grid)
    pos = [(0, 3), (0, 2), (0, 1), (0, 0)]
    assert shield(gmap, pos, [RIGHT] * 4) == [STAY] * 4
    pos = [(0, 2), (0, 1), (0, 0)]
    assert shield(gmap, pos, [RIGHT] * 3) == [RIGHT] * 3


def test_chain_into_staying_agent():
    """Check a mover into an agent that chose to stay is stopped, and so is its follower."""
    pos = [(0, 2), (0, 1), (0, 0)]
    assert shield(_open(1, 4), pos, [STAY, RIGHT, RIGHT]) == [STAY, STAY, STAY]


def test_rotation_is_allowed():
    """Check four agents rotating around a 2x2 block all move (following is allowed)."""
    pos = [(0, 0), (0, 1), (1, 1), (1, 0)]
    acts = [RIGHT, DOWN, LEFT, UP]
    assert shield(_open(2, 2), pos, acts) == acts
    assert _valid(_open(2, 2), pos, acts)


def test_random_dense_cases_always_valid():
    """Check shielded steps are valid under the validator on many random dense cases."""
    rng = np.random.default_rng(0)
    for trial in range(400):
        h, w = rng.integers(3, 9, size=2)
        grid = (rng.random((h, w)) < 0.2).astype(np.uint8)
        gmap = GridMap(grid)
        free = gmap.free_cells()
        if len(free) < 2:
            continue
        n = int(rng.integers(2, len(free) + 1))
        pos = [free[i] for i in rng.choice(len(free), size=n, replace=False)]
        tie = ("lowest_id", "all_stay")[trial % 2]
        for _ in range(5):
            acts = [int(a) for a in rng.integers(0, 5, size=n)]
            safe = shield(gmap, pos, acts, vertex_tie=tie)
            assert all(s in (a, STAY) for s, a in zip(safe, acts))
            assert _valid(gmap, pos, safe), (grid, pos, acts, safe)
            pos = apply_actions(pos, safe)


def test_bad_input():
    """Check duplicate positions, bad actions and length mismatches raise."""
    gmap = _open()
    with pytest.raises(ValueError):
        shield(gmap, [(0, 0), (0, 0)], [STAY, STAY])
    with pytest.raises(ValueError):
        shield(gmap, [(0, 0)], [7])
    with pytest.raises(ValueError):
        shield(gmap, [(0, 0)], [STAY, STAY])
