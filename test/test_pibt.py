"""The PIBT shield: deadlocks that freeze the idle shield, validity, priorities, preferences."""

import math
import random
from collections import Counter

import numpy as np
import pytest

from gatgs_ros.config import load_config
from gatgs_ros.core.arbiter import Arbiter, ShieldSettings
from gatgs_ros.core.astar import DistanceCache
from gatgs_ros.core.grid import DOWN, LEFT, RIGHT, STAY, UP, GridMap
from gatgs_ros.core.pibt import Priorities, pibt_step
from gatgs_ros.core.preferences import (
    PreferenceRule, check_preferences, distance_preferences, logit_preferences, uniforms,
)
from gatgs_ros.core.shielding import apply_actions, shield
from gatgs_ros.core.validate import first_violation


def _settings(shield_name="pibt", **over):
    return ShieldSettings.from_config(load_config("sim")["shielding"],
                                      dict(shield=shield_name, **over))


def _greedy_preferences(gmap, positions, goals, dist):
    return [distance_preferences(dist.field(g), gmap, p) for p, g in zip(positions, goals)]


def _run(gmap, starts, goals, shield_name, steps=40, **over):
    """Roll greedy distance preferences out under one shield; return the trajectories."""
    dist = DistanceCache(gmap)
    arbiter = Arbiter(_settings(shield_name, **over), gmap, goals, dist)
    positions, paths = list(starts), [[s] for s in starts]
    for _ in range(steps):
        if positions == list(goals):
            break
        prefs = _greedy_preferences(gmap, positions, goals, dist)
        actions = arbiter.resolve(positions, [p[0] for p in prefs], prefs)
        positions = apply_actions(positions, actions)
        for path, cell in zip(paths, positions):
            path.append(cell)
    assert first_violation(gmap, paths, starts) is None
    return paths, positions


def _corridor_with_bay():
    """A 1-wide corridor (row 1) with a one-cell bay below column 2."""
    grid = np.ones((3, 7), dtype=np.uint8)
    grid[1, :] = 0
    grid[2, 2] = 0
    return GridMap(grid)


def test_head_on_corridor():
    """Two robots meeting head-on in a corridor: idle freezes, PIBT lets one into the bay."""
    gmap = _corridor_with_bay()
    starts, goals = [(1, 1), (1, 4)], [(1, 5), (1, 0)]
    _, idle_end = _run(gmap, starts, goals, "idle")
    assert idle_end != goals
    _, pibt_end = _run(gmap, starts, goals, "pibt")
    assert pibt_end == goals


def test_ring_of_four():
    """Four robots on a 2x2 block each wanting the diagonal cell: they rotate under PIBT."""
    gmap = GridMap(np.zeros((2, 2), dtype=np.uint8))
    starts = [(0, 0), (0, 1), (1, 1), (1, 0)]
    goals = [(1, 1), (1, 0), (0, 0), (0, 1)]
    _, idle_end = _run(gmap, starts, goals, "idle")
    assert idle_end == starts  # nobody can enter an occupied cell that stays occupied
    _, pibt_end = _run(gmap, starts, goals, "pibt")
    assert pibt_end == goals


def test_parked_robot_gives_way():
    """A robot parked on its goal in a corridor blocks idle forever; PIBT pushes it aside."""
    grid = np.ones((3, 5), dtype=np.uint8)
    grid[1, :] = 0  # corridor (1, 0) .. (1, 4)
    grid[0, 2] = 0  # a bay above the parked robot
    gmap = GridMap(grid)
    starts, goals = [(1, 0), (1, 2)], [(1, 4), (1, 2)]  # robot 1 sits on its goal
    _, idle_end = _run(gmap, starts, goals, "idle")
    assert idle_end == [(1, 1), (1, 2)]  # robot 0 waits behind the parked robot forever
    paths, pibt_end = _run(gmap, starts, goals, "pibt")
    assert pibt_end == goals
    assert any(c != (1, 2) for c in paths[1])  # robot 1 left its goal and came back


def _grid(*rows):
    """A map from text rows: ``#`` an obstacle, ``.`` free."""
    return GridMap(np.array([[ch == "#" for ch in row] for row in rows], dtype=np.uint8))


# Each scenario livelocks or deadlocks plain PIBT and is solved with swap: the map,
# the starts, the goals.
SWAP_SCENARIOS = {
    # Head-on in a corridor whose far end is a dead end (robot 0's goal); the room to
    # pass is the junction at the other end, behind robot 0: pushing sends robot 1
    # into the dead end, swapping walks both back to the junction.
    "two_robot_swap": (_grid("#####.", "......", "#####."), [(1, 3), (1, 2)],
                       [(1, 0), (1, 5)]),
    # Robot 0 must reach the bottom of a dead-end corridor that robot 1 has to leave.
    "dead_end": (_grid(".....", "##.##", "##.##", "##.##", "##.##"), [(1, 2), (2, 2)],
                 [(4, 2), (0, 0)]),
    # Robot 0's goal is halfway down a dead end, robot 1's at its bottom, robot 1
    # behind robot 0: entering first would shut robot 1 out, so robot 0 clears the way.
    "clear": (_grid("...", "#.#", "#.#", "#.#"), [(1, 1), (0, 1)], [(2, 1), (3, 1)]),
}


@pytest.mark.parametrize("name", sorted(SWAP_SCENARIOS))
def test_swap_solves_what_plain_pibt_cannot(name):
    """Corridor, dead-end and clear scenarios: stuck without swap, home with it, all valid."""
    gmap, starts, goals = SWAP_SCENARIOS[name]
    _, plain_end = _run(gmap, starts, goals, "pibt", swap=False)
    assert plain_end != goals
    _, swap_end = _run(gmap, starts, goals, "pibt", swap=True)
    assert swap_end == goals


def test_swap_pulls_the_robot_behind_into_the_cell_left():
    """The first step of a required swap: robot 0 backs off and pulls robot 1 after it."""
    gmap, starts, goals = SWAP_SCENARIOS["two_robot_swap"]
    dist = DistanceCache(gmap)
    prefs = _greedy_preferences(gmap, starts, goals, dist)
    fields = [dist.field(g) for g in goals]
    assert prefs[0][0] == LEFT  # robot 0 wants robot 1's cell
    assert pibt_step(gmap, starts, prefs, [0, 1]) == [LEFT, LEFT]  # plain: a push
    assert pibt_step(gmap, starts, prefs, [0, 1], goals, fields) == [RIGHT, RIGHT]
    # a robot that sent one action is never pulled
    assert pibt_step(gmap, starts, [prefs[0], [STAY]], [0, 1], goals, fields) == [RIGHT, STAY]


def test_swap_leaves_open_maps_alone():
    """Where robots can pass, swap changes nothing: a wide-open head-on meeting pushes."""
    gmap = GridMap(np.zeros((3, 5), dtype=np.uint8))
    starts, goals = [(1, 1), (1, 2)], [(1, 4), (1, 0)]
    dist = DistanceCache(gmap)
    prefs = _greedy_preferences(gmap, starts, goals, dist)
    fields = [dist.field(g) for g in goals]
    assert pibt_step(gmap, starts, prefs, [0, 1], goals, fields) \
        == pibt_step(gmap, starts, prefs, [0, 1])


def test_hindrance_leaves_the_cell_a_neighbour_needs():
    """Of two moves equally close to its goal, a robot takes the one no unplanned neighbour needs.

    Robot 0 at the centre of an open 3x3 map wants the top-right corner: up and
    right both bring it one step away.  Robot 1 in the top-left corner wants the
    top middle, the cell "up" reaches; "right" is in nobody's way.
    """
    gmap = GridMap(np.zeros((3, 3), dtype=np.uint8))
    starts, goals = [(1, 1), (0, 0)], [(0, 2), (0, 1)]
    dist = DistanceCache(gmap)
    fields = [dist.field(g) for g in goals]
    prefs = [[UP, RIGHT, STAY, LEFT, DOWN], [RIGHT, DOWN, STAY, UP, LEFT]]
    assert pibt_step(gmap, starts, prefs, [0, 1], goals, fields) == [UP, DOWN]
    assert pibt_step(gmap, starts, prefs, [0, 1], goals, fields, hindrance=True) == [RIGHT, RIGHT]
    # a neighbour that has planned (here: to stay) is in nobody's way any more
    staying = [prefs[0], [STAY]]
    assert pibt_step(gmap, starts, staying, [1, 0], goals, fields, hindrance=True) == [UP, STAY]
    # moves the order does not rank side by side keep the robot's order
    apart = [[UP, STAY, RIGHT, LEFT, DOWN], prefs[1]]
    assert pibt_step(gmap, starts, apart, [0, 1], goals, fields, hindrance=True) == [UP, DOWN]
    # alone, a robot's order is never changed
    assert pibt_step(gmap, starts[:1], prefs[:1], [0], goals[:1], fields[:1],
                     hindrance=True) == [UP]
    with pytest.raises(ValueError, match="hindrance needs"):
        pibt_step(gmap, starts, prefs, [0, 1], hindrance=True)


def test_random_dense_cases_always_validate():
    """Random preferences on dense random maps: every PIBT step is conflict-free."""
    rng = random.Random(7)
    for trial in range(60):
        h, w = rng.randint(3, 9), rng.randint(3, 9)
        grid = (np.random.default_rng(trial).random((h, w)) < 0.2).astype(np.uint8)
        gmap = GridMap(grid)
        free = [(r, c) for r in range(h) for c in range(w) if grid[r, c] == 0]
        n = rng.randint(1, len(free))
        positions = rng.sample(free, n)
        goals = rng.sample(free, n)
        dist = DistanceCache(gmap)
        fields = [dist.field(g) for g in goals]
        for step in range(10):
            prefs = [rng.sample(range(5), rng.randint(1, 5)) for _ in positions]
            order = rng.sample(range(n), n)
            swap, hindrance = step % 2 == 1, step % 4 >= 2
            with_fields = swap or hindrance
            actions = pibt_step(gmap, positions, prefs, order, goals if with_fields else None,
                                fields if with_fields else None, swap=swap, hindrance=hindrance)
            after = apply_actions(positions, actions)
            assert first_violation(gmap, [[a, b] for a, b in zip(positions, after)]) is None
            for i, a in enumerate(actions):  # a robot moves only to an action it listed
                assert a == STAY or a in prefs[i]
            positions = after


def test_highest_priority_gets_its_first_choice():
    """Two robots want the same free cell: the one first in the order gets it."""
    gmap = GridMap(np.zeros((3, 3), dtype=np.uint8))
    positions = [(1, 0), (1, 2)]
    prefs = [[RIGHT, STAY], [LEFT, STAY]]
    assert pibt_step(gmap, positions, prefs, [1, 0]) == [STAY, LEFT]
    assert pibt_step(gmap, positions, prefs, [0, 1]) == [RIGHT, STAY]


def test_priority_inheritance_pushes_and_backtracks():
    """A robot asked to leave may not swap with the asker; stuck, it makes the asker backtrack."""
    corridor = GridMap(np.zeros((1, 3), dtype=np.uint8))
    # robot 0 at (0,0) wants right; robot 1 at (0,1) is pushed on to (0,2)
    assert pibt_step(corridor, [(0, 0), (0, 1)], [[RIGHT], [STAY, LEFT, RIGHT]], [0, 1]) \
        == [RIGHT, RIGHT]
    # robot 1 has nowhere to go but the asker's cell: robot 0 takes its second choice
    end = GridMap(np.zeros((1, 2), dtype=np.uint8))
    assert pibt_step(end, [(0, 0), (0, 1)], [[RIGHT, STAY], [LEFT, STAY]], [0, 1]) \
        == [STAY, STAY]


def test_priorities_grow_away_from_goal_and_reset():
    """Priorities: start distance breaks ties, +1 per step away from the goal, reset at it."""
    p = Priorities([3, 5, 5])
    p.update([False, False, False])
    assert p.order() == [1, 2, 0]
    p.update([False, True, False])  # robot 1 reached its goal: back to 0
    assert p.waiting == [2, 0, 2]
    assert p.order() == [2, 0, 1]  # equal waits: the farther start (5 > 3) first


def test_distance_preferences_prefer_the_goal_and_stay_there():
    """Distance orders: the moves towards the goal first; at the goal, stay first."""
    gmap = GridMap(np.zeros((3, 3), dtype=np.uint8))
    field = DistanceCache(gmap).field((2, 2))
    order = distance_preferences(field, gmap, (0, 0))
    assert set(order[:2]) == {DOWN, RIGHT} and order[2] == STAY
    assert order[3:] == (UP, LEFT)  # off the map: last
    assert distance_preferences(field, gmap, (2, 2))[0] == STAY
    assert distance_preferences(field, gmap, (0, 0), first=RIGHT)[0] == RIGHT


def test_sorted_logit_preferences_mask_obstacles():
    """Sorted: by logit, ties by index; a blocked move goes last even with the top logit."""
    grid = np.zeros((3, 3), dtype=np.uint8)
    grid[0, 1] = 1
    gmap = GridMap(grid)
    rule = PreferenceRule("sorted", 1.0, 0)
    assert logit_preferences([9.0, 1.0, 2.0, 2.0, 0.5], gmap, (1, 1), rule, 0, 0) \
        == (LEFT, RIGHT, DOWN, STAY, UP)


def test_distance_weight_lowers_moves_away_from_the_goal():
    """distance_weight w: each logit drops by w x its move's change in goal distance."""
    gmap = GridMap(np.zeros((3, 3), dtype=np.uint8))
    field = DistanceCache(gmap).field((1, 2))  # the goal is right of the centre
    logits = [0.0, 0.0, 1.0, 0.4, 0.5]         # the net prefers left, then stay
    plain = PreferenceRule("sorted", 1.0, 0)
    assert logit_preferences(logits, gmap, (1, 1), plain, 0, 0)[:3] == (LEFT, STAY, RIGHT)
    # w = 1: right 0.4 + 1 = 1.4, left 1 - 1 = 0, up/down 0 - 1, stay 0.5
    weighted = PreferenceRule("sorted", 1.0, 0, 1.0)
    assert logit_preferences(logits, gmap, (1, 1), weighted, 0, 0, field) \
        == (RIGHT, STAY, LEFT, UP, DOWN)


def test_sampled_preferences_follow_the_softmax():
    """Sampled: first-choice frequencies match softmax(logits / T), computed independently."""
    gmap = GridMap(np.zeros((3, 3), dtype=np.uint8))
    logits = [1.0, 0.0, -1.0, 0.5, 0.2]
    for t in (1.0, 0.5):
        rule = PreferenceRule("sampled", t, 3)
        firsts = Counter(logit_preferences(logits, gmap, (1, 1), rule, 4, step)[0]
                         for step in range(20000))
        z = sum(math.exp(x / t) for x in logits)
        for a in range(5):
            assert abs(firsts[a] / 20000 - math.exp(logits[a] / t) / z) < 0.015
    # a blocked move is never drawn first
    rule = PreferenceRule("sampled", 1.0, 3)
    corner = [logit_preferences(logits, gmap, (0, 0), rule, 0, s) for s in range(500)]
    assert all(o[0] not in (UP, LEFT) and o[3:] == (UP, LEFT) for o in corner)


def test_draws_are_keyed_by_seed_robot_and_step():
    """The counter-based draws are a pure function of (seed, robot, step), different per key."""
    assert uniforms(1, 2, 3) == uniforms(1, 2, 3)
    keys = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
    assert len({tuple(uniforms(*k)) for k in keys}) == len(keys)
    values = [u for s in range(200) for u in uniforms(0, 0, s)]
    assert all(0.0 < u < 1.0 for u in values)
    assert abs(sum(values) / len(values) - 0.5) < 0.03


def test_check_preferences():
    """Only permutations of the five actions pass."""
    assert check_preferences([4, 0, 1, 2, 3]) is None
    assert check_preferences([0, 0, 1, 2, 3]) is not None
    assert check_preferences([0, 1, 2, 3]) is not None
    assert check_preferences([0, 1, 2, 3, 200]) is not None


@pytest.mark.parametrize("override", [
    {"shield": "coin"}, {"preferences": "best"}, {"temperature": 0.0},
    {"temperature": float("nan")}, {"temperature": "hot"}, {"seed": -1}, {"seed": 1.5},
    {"vertex_tie": "coin"}, {"colour": "red"}, {"distance_weight": -1.0},
    {"distance_weight": float("inf")}, {"swap": "yes"}, {"swap": 1}, {"hindrance": "on"},
    {"arbitration": "vote"},
])
def test_bad_settings_are_one_clear_error(override):
    """A bad shield, preference kind, temperature, seed or an unknown key raises ValueError."""
    cfg = dict(load_config("sim")["shielding"])
    cfg.update(override)
    with pytest.raises(ValueError) as err:
        ShieldSettings.from_config(cfg)
    assert "\n" not in str(err.value)


def test_idle_arbiter_is_the_paper_shield():
    """The idle arbiter gives exactly the paper shield's actions."""
    gmap = GridMap(np.zeros((4, 4), dtype=np.uint8))
    rng = random.Random(1)
    arbiter = Arbiter(_settings("idle"), gmap, [(0, 0)] * 6)
    for _ in range(30):
        positions = rng.sample([(r, c) for r in range(4) for c in range(4)], 6)
        actions = [rng.randrange(5) for _ in positions]
        assert arbiter.resolve(positions, actions) == shield(gmap, positions, actions)
