"""PIBT negotiated robot to robot: central PIBT's moves exactly, safe with silent robots."""

import random

import numpy as np
import pytest

from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.grid import DOWN, LEFT, RIGHT, STAY, UP, GridMap
from gatgs_ros.core.maps import maze
from gatgs_ros.core.negotiation import negotiate_step, neighbour_ids
from gatgs_ros.core.pibt import Priorities, pibt_step
from gatgs_ros.core.preferences import distance_preferences
from gatgs_ros.core.shielding import apply_actions
from gatgs_ros.core.validate import first_violation


def _random_map(rng, trial):
    if trial % 2:
        return GridMap(maze(random.Random(trial), 11, 11))
    h, w = rng.randint(3, 12), rng.randint(3, 12)
    return GridMap((np.random.default_rng(trial).random((h, w)) < 0.25).astype(np.uint8))


def _free(gmap):
    h, w = gmap.grid.shape
    return [(r, c) for r in range(h) for c in range(w) if gmap.grid[r, c] == 0]


# What one robot sends in a step at most, whatever the crowd: one hello, one turn, a
# request and a reservation per choice (five actions, and its stay), a reply to a
# request and to a pull, one pull, one left.
BOUNDS = {"hello": 1, "turn": 1, "request": 4, "reserve": 6, "reply": 2, "pull": 1, "left": 1}


def _assert_bounded(tally):
    for kind, most in BOUNDS.items():
        assert max(tally.sent[kind], default=0) <= most, kind


def test_random_steps_equal_central_pibt():
    """Random maps, crowds, orders and priorities: every swap/hindrance setting, same moves."""
    rng = random.Random(1)
    steps = 0
    for trial in range(120):
        gmap = _random_map(rng, trial)
        free = _free(gmap)
        n = rng.randint(1, len(free))
        pos, goals = rng.sample(free, n), rng.sample(free, n)
        dist = DistanceCache(gmap)
        fields = [dist.field(g) for g in goals]
        waiting = [rng.randint(0, 3) for _ in range(n)]
        base = [rng.randint(0, 5) for _ in range(n)]
        order = sorted(range(n), key=lambda i: (-waiting[i], -base[i], i))
        for _ in range(3):
            prefs = [rng.sample(range(5), rng.randint(1, 5)) for _ in pos]
            for swap in (False, True):
                for hindrance in (False, True):
                    central = pibt_step(gmap, pos, prefs, order, goals, fields, swap, hindrance)
                    negotiated, tally = negotiate_step(gmap, pos, prefs, waiting, base, goals,
                                                       dist.field, swap, hindrance)
                    assert negotiated == central
                    _assert_bounded(tally)
                    steps += 1
            pos = apply_actions(pos, central)
    assert steps >= 1000


def test_rollouts_in_corridors_equal_central_pibt_and_swap():
    """Greedy crowds in mazes, many steps: the swap pulls happen and still nothing differs."""
    rng = random.Random(3)
    pulls = 0
    for trial in range(12):
        gmap = GridMap(maze(random.Random(trial), 15, 15))
        free = _free(gmap)
        n = len(free) // 3
        pos, goals = rng.sample(free, n), rng.sample(free, n)
        dist = DistanceCache(gmap)
        fields = [dist.field(g) for g in goals]
        priorities = Priorities([dist.distance(p, g) for p, g in zip(pos, goals)])
        for _ in range(25):
            priorities.update([p == g for p, g in zip(pos, goals)])
            prefs = [distance_preferences(f, gmap, p) for f, p in zip(fields, pos)]
            central = pibt_step(gmap, pos, prefs, priorities.order(), goals, fields, True, True)
            negotiated, tally = negotiate_step(gmap, pos, prefs, priorities.waiting,
                                               priorities.base, goals, dist.field, True, True)
            assert negotiated == central
            pulls += tally.total("pull")
            pos = apply_actions(pos, central)
    assert pulls > 20


def test_neighbours_are_the_robots_within_two_moves():
    """An L-shaped wall: two cells apart in a straight line but four moves round it."""
    grid = np.zeros((3, 3), dtype=np.uint8)
    grid[0, 1] = grid[1, 1] = 1
    gmap = GridMap(grid)
    pos = [(0, 0), (0, 2), (2, 1), (1, 0)]
    # (0,0)-(1,0): 1 move; (0,0)-(2,1): 3 moves; (0,0)-(0,2): 5 moves; (2,1)-(0,2): 3
    assert neighbour_ids(gmap.adjacency(), pos) == [[3], [], [3], [0, 2]]


def test_a_push_through_lower_robots_reaches_a_higher_one():
    """Why the turn walks the whole cluster: the top robot's push arrives from far away.

    A corridor: robot 0 (highest) pushes 1, 2, 3 (lowest) ahead of it into robot 4
    (second highest) four cells away, which no robot near 4 outranks.  Central PIBT
    moves the whole train right; robot 4 planning first on its own would push the
    train back into robot 0.
    """
    grid = np.ones((3, 8), dtype=np.uint8)
    grid[1, :] = 0
    gmap = GridMap(grid)
    pos = [(1, 0), (1, 1), (1, 2), (1, 3), (1, 4)]
    prefs = [[RIGHT, STAY], [LEFT, RIGHT, STAY], [LEFT, RIGHT, STAY], [LEFT, RIGHT, STAY],
             [LEFT, RIGHT, STAY]]
    waiting, base = [9, 0, 0, 0, 8], [0, 0, 0, 0, 0]
    goals = [(1, 7), (1, 0), (1, 0), (1, 0), (1, 0)]
    dist = DistanceCache(gmap)
    actions, tally = negotiate_step(gmap, pos, prefs, waiting, base, goals, dist.field,
                                    swap=False)
    assert actions == [RIGHT] * 5
    assert actions == pibt_step(gmap, pos, prefs, [0, 4, 1, 2, 3])
    assert tally.clusters == 1 and tally.total("request") == 4 and tally.total("reply") == 4


def test_message_counts_of_a_hand_worked_step():
    """Two robots side by side, one pushing the other: hellos, one request, one reply."""
    grid = np.zeros((1, 4), dtype=np.uint8)
    gmap = GridMap(grid)
    pos, goals = [(0, 0), (0, 1)], [(0, 3), (0, 1)]
    dist = DistanceCache(gmap)
    actions, tally = negotiate_step(gmap, pos, [[RIGHT, STAY], [STAY, RIGHT]], [1, 0], [3, 0],
                                    goals, dist.field, swap=False)
    assert actions == [RIGHT, RIGHT]
    assert tally.sent["hello"] == [1, 1]  # one broadcast each
    assert tally.sent["request"] == [1, 0] and tally.sent["reply"] == [0, 1]
    # robot 0 reserves (0,1); robot 1, barred from (0,0) and its own cell, reserves (0,2)
    assert tally.sent["reserve"] == [1, 1]
    assert tally.sent["turn"] == [0, 0]  # robot 1 was planned in robot 0's session
    lone, tally = negotiate_step(gmap, [(0, 0)], [[RIGHT]], [0], [0], [(0, 3)], dist.field)
    assert lone == [RIGHT] and sum(tally.per_robot()) == 0


def test_a_far_away_robot_sends_nothing_to_another_cluster():
    """Two pairs far apart are two clusters: no message crosses between them."""
    gmap = GridMap(np.zeros((1, 12), dtype=np.uint8))
    pos = [(0, 0), (0, 1), (0, 10), (0, 11)]
    goals = [(0, 3), (0, 4), (0, 8), (0, 7)]
    dist = DistanceCache(gmap)
    prefs = [[RIGHT, STAY]] * 2 + [[LEFT, STAY]] * 2
    _, tally = negotiate_step(gmap, pos, prefs, [0] * 4, [3, 3, 2, 4], goals, dist.field)
    assert tally.clusters == 2
    assert tally.sent["hello"] == [1, 1, 1, 1]


@pytest.mark.parametrize("fault", ["silent", "crashing"])
def test_silent_or_crashing_robots_never_cause_a_collision(fault):
    """Random dense steps with robots that never answer, or die mid-negotiation: all safe."""
    rng = random.Random(11)
    faulty_moves = 0
    for trial in range(60):
        gmap = _random_map(rng, trial)
        free = _free(gmap)
        n = rng.randint(2, len(free)) if len(free) > 1 else 1
        pos, goals = rng.sample(free, n), rng.sample(free, n)
        dist = DistanceCache(gmap)
        for step in range(4):
            prefs = [rng.sample(range(5), rng.randint(1, 5)) for _ in pos]
            faulty = frozenset(rng.sample(range(n), rng.randint(1, max(1, n // 4))))
            kw = {fault: faulty}
            actions, _ = negotiate_step(gmap, pos, prefs, [step] * n, list(range(n)), goals,
                                        dist.field, step % 2 == 0, step >= 2, **kw)
            after = apply_actions(pos, actions)
            assert first_violation(gmap, [[a, b] for a, b in zip(pos, after)]) is None
            for i, a in enumerate(actions):
                assert a == STAY or a in prefs[i]
                if i in faulty:
                    faulty_moves += a != STAY
            pos = after
    if fault == "silent":
        assert faulty_moves == 0


def test_asking_a_silent_robot_backtracks_and_keeps_its_cell_empty():
    """Robot 0 wants the silent robot's cell: it takes its second choice, nobody enters."""
    gmap = GridMap(np.zeros((3, 3), dtype=np.uint8))
    pos, goals = [(1, 0), (1, 1), (0, 1)], [(1, 2), (1, 1), (0, 1)]
    dist = DistanceCache(gmap)
    prefs = [[RIGHT, UP, STAY], [STAY], [DOWN, STAY]]
    actions, tally = negotiate_step(gmap, pos, prefs, [5, 0, 4], [0, 0, 0], goals, dist.field,
                                    swap=False, silent=frozenset({1}))
    # robot 2 may not enter (1,1) either: robot 0 keeps the cell it asked for reserved
    assert actions == [UP, STAY, STAY]
    assert tally.sent["request"][0] == 1
    assert tally.sent["hello"][1] == 0 and tally.sent["reply"][1] == 0
