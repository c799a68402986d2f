"""Local observation channels on hand-made grids (paper section 4.2)."""

import numpy as np
import pytest

from gatgs_ros.core.astar import DistanceCache, path_along_field
from gatgs_ros.core.grid import GridMap
from gatgs_ros.policy.observation import (
    AGENTS, GOAL, OBSTACLES, PATH, build_observation, build_observations, goal_projection,
    intercepted_path, visible_neighbours,
)

FOV = (7, 7)


def _open(h=15, w=15):
    return GridMap(np.zeros((h, w), dtype=np.uint8))


def _cells(channel):
    return sorted((int(r) - 3, int(c) - 3) for r, c in zip(*np.nonzero(channel)))


def test_off_map_cells_are_obstacles():
    """Check cells beyond the map edge read as obstacles, inner obstacles too."""
    grid = np.zeros((10, 10), dtype=np.uint8)
    grid[1, 2] = 1
    obs = build_observation(GridMap(grid), (0, 0), (5, 5), None, [], FOV)
    ch = obs[OBSTACLES]
    assert ch[:3, :].all() and ch[:, :3].all()  # rows/cols above and left of the map
    assert ch[3 + 1, 3 + 2] == 1
    assert ch[3:, 3:].sum() == 1


@pytest.mark.parametrize("goal, expected", [
    ((2, 9), (-3, 0)),     # straight up
    ((14, 9), (3, 0)),     # straight down
    ((9, 0), (0, -3)),     # straight left
    ((9, 14), (0, 3)),     # straight right
    ((0, 0), (-3, -3)),    # diagonal corner
    ((1, 12), (-3, 1)),    # up-right: 8 up, 3 right -> top edge, col 1.125 -> 1
    ((7, 14), (-1, 3)),    # right edge: 2 up over 5 right -> row -1.2 -> -1
    ((10, 1), (0, -3)),    # left edge: 1 down over 8 left -> row 0.375 -> 0
    ((13, 14), (2, 3)),    # 4 down, 5 right: row 2.4 -> 2
    ((11, 9), (2, 0)),     # inside the FOV: the goal itself
])
def test_goal_channel_and_projection(goal, expected):
    """Check the goal, or its boundary projection along the ray, on each side."""
    obs = build_observation(_open(), (9, 9), goal, None, [], FOV)
    assert _cells(obs[GOAL]) == [expected]


def test_projection_rounds_half_away_from_zero():
    """Check exact integer rounding: 2.5 goes to 3, -2.5 to -3."""
    assert goal_projection(6, 5, FOV) == (3, 3)  # 5 * 3 / 6 = 2.5
    assert goal_projection(-6, -5, FOV) == (-3, -3)
    assert goal_projection(10, 1, FOV) == (3, 0)  # 0.3


def test_path_clipped_at_first_fov_exit():
    """Check the path channel holds the prefix of the path up to its first FOV exit."""
    path = [(9, 9), (8, 9), (7, 9), (6, 9), (5, 9), (5, 10), (6, 10), (7, 10)]
    assert intercepted_path(path, (9, 9), FOV) == [(0, 0), (-1, 0), (-2, 0), (-3, 0)]
    obs = build_observation(_open(), (9, 9), (7, 10), path, [], FOV)
    assert _cells(obs[PATH]) == [(-3, 0), (-2, 0), (-1, 0), (0, 0)]


def test_path_channel_from_static_astar_and_disabled():
    """Check the channel follows the static A* path, and stays empty when switched off."""
    gmap = _open()
    path = path_along_field(DistanceCache(gmap).field((9, 14)), (9, 9))
    obs = build_observation(gmap, (9, 9), (9, 14), path, [], FOV)
    assert _cells(obs[PATH]) == [(0, 0), (0, 1), (0, 2), (0, 3)]
    off = build_observation(gmap, (9, 9), (9, 14), path, [], FOV, use_path_channel=False)
    assert not off[PATH].any()


def test_agents_channel_and_visibility():
    """Check other agents appear at their offsets, the agent itself does not."""
    positions = [(5, 5), (5, 8), (2, 2), (9, 5), (5, 9)]
    seen = visible_neighbours(positions, FOV)
    assert seen[0] == [(1, 0, 3), (2, -3, -3)]
    assert seen[1] == [(0, 0, -3), (4, 0, 1)]
    obs = build_observation(_open(), positions[0], (0, 0), None, seen[0], FOV)
    assert _cells(obs[AGENTS]) == [(-3, -3), (0, 3)]
    with pytest.raises(ValueError):
        build_observation(_open(), (5, 5), (0, 0), None, [(1, 4, 0)], FOV)


def test_batched_equals_single():
    """Check a batch of observations equals the single-agent builder row by row."""
    rng = np.random.default_rng(1)
    grid = (rng.random((12, 12)) < 0.2).astype(np.uint8)
    gmap = GridMap(grid)
    free = gmap.free_cells()
    idx = rng.choice(len(free), size=12, replace=False)
    positions, goals = [free[i] for i in idx[:6]], [free[i] for i in idx[6:]]
    cache = DistanceCache(gmap)
    paths = [path_along_field(cache.field(g), p) for p, g in zip(positions, goals)]
    seen = visible_neighbours(positions, FOV)
    batch = build_observations(gmap, positions, goals, paths, seen, FOV)
    for i in range(6):
        single = build_observation(gmap, positions[i], goals[i], paths[i], seen[i], FOV)
        assert np.array_equal(batch[i], single)
