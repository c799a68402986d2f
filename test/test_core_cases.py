"""Random maps and cases follow the paper's rules; validate_case names each broken rule."""

import numpy as np
import pytest

from gatgs_ros.core.astar import UNREACHABLE, DistanceCache
from gatgs_ros.core.cases import (
    Case, InvalidCaseError, Preset, draw_distinct_cases, max_draws, random_case, random_map,
    validate_case)
from gatgs_ros.core.grid import GridMap
from gatgs_ros.presets import CATEGORY_1, CATEGORY_2, DENSE, LIFELONG, PRESETS, generate_cases


def _assert_paper_rules(case):
    cells = list(case.starts) + list(case.goals)
    assert len(set(cells)) == 2 * case.num_agents
    cache = DistanceCache(case.gmap)
    for start, goal in zip(case.starts, case.goals):
        assert case.gmap.is_free(start) and case.gmap.is_free(goal)
        assert cache.distance(start, goal) != UNREACHABLE


def test_random_map_has_the_asked_obstacle_count_and_is_seeded():
    gmap = random_map(20, 20, 0.1, np.random.default_rng(3))
    assert gmap.grid.shape == (20, 20) and int(gmap.grid.sum()) == 40
    again = random_map(20, 20, 0.1, np.random.default_rng(3))
    assert (gmap.grid == again.grid).all()
    assert int(random_map(65, 65, 0.1, np.random.default_rng(0)).grid.sum()) == round(422.5)


def test_random_case_follows_the_rules_even_with_walled_off_pockets():
    grid = np.zeros((9, 9), dtype=np.uint8)
    grid[4, :] = 1          # two halves that cannot reach each other
    grid[0, 1] = grid[1, 0] = 1   # and an isolated corner cell (0, 0)
    gmap = GridMap(grid)
    for seed in range(30):
        case = random_case(gmap, 12, np.random.default_rng(seed))
        _assert_paper_rules(case)
        assert (0, 0) not in case.starts + case.goals
        validate_case(case)


def test_random_case_refuses_too_many_agents():
    gmap = GridMap(np.zeros((3, 3), dtype=np.uint8))
    with pytest.raises(InvalidCaseError, match="free cells"):
        random_case(gmap, 5, np.random.default_rng(0))


def _case(starts, goals, grid=None):
    grid = np.array([[0, 0, 0, 1, 0],
                     [0, 1, 0, 1, 0],
                     [0, 0, 0, 1, 0]], dtype=np.uint8) if grid is None else grid
    return Case(GridMap(grid), tuple(starts), tuple(goals))


@pytest.mark.parametrize("starts, goals, message", [
    ([(1, 1)], [(0, 0)], "on an obstacle"),
    ([(0, 0)], [(1, 1)], "on an obstacle"),
    ([(0, 7)], [(0, 0)], "off the"),
    ([(0, 0), (0, 0)], [(2, 0), (2, 2)], "duplicate starts"),
    ([(0, 0), (0, 1)], [(2, 0), (2, 0)], "duplicate goals"),
    ([(0, 0), (0, 1)], [(2, 0), (0, 0)], "agent 1's goal"),
    ([(0, 0)], [(0, 0)], "its own goal"),
    ([(0, 0)], [(0, 4)], "unreachable"),
    ([(0, 0)] * 6, [(2, 2)] * 6, "free cells"),
    ([(0, 0)], [], "starts but"),
    ([], [], "at least one agent"),
])
def test_validate_case_names_the_problem(starts, goals, message):
    with pytest.raises(InvalidCaseError, match=message):
        validate_case(_case(starts, goals))


def test_allow_overlap_lifts_only_the_overlap_rule():
    case = _case([(0, 0), (0, 1)], [(0, 1), (2, 0)])
    validate_case(case, allow_overlap=True)
    with pytest.raises(InvalidCaseError, match="duplicate"):
        validate_case(_case([(0, 0), (0, 0)], [(0, 1), (2, 0)]), allow_overlap=True)


def test_presets_are_table_1():
    assert set(CATEGORY_1 + CATEGORY_2) == {
        "20x20_10", "28x28_20", "35x35_30", "40x40_40", "45x45_50", "65x65_100",
        "50x50_10", "50x50_20", "50x50_30", "50x50_40", "50x50_50", "50x50_60", "50x50_100"}
    assert set(PRESETS) == set(CATEGORY_1 + CATEGORY_2 + DENSE + LIFELONG)
    assert set(LIFELONG) - set(DENSE) == {"random_20x20_8", "random_20x20_16",
                                          "random_20x20_32"}
    assert CATEGORY_1 == ("20x20_10", "28x28_20", "35x35_30", "40x40_40", "45x45_50",
                          "65x65_100")
    assert CATEGORY_2[:6] == tuple(f"50x50_{m}" for m in (10, 20, 30, 40, 50, 60))
    assert PRESETS["20x20_10"] == Preset("20x20_10", 20, 20, 10, 0.1, draws_per_case=10)
    assert all(p.density == 0.1 for p in PRESETS.values())


def _two_wide(grid):
    """Whether every free cell lies in a free 2x2 block (corridors at least 2 wide)."""
    free = grid == 0
    block = free[:-1, :-1] & free[1:, :-1] & free[:-1, 1:] & free[1:, 1:]
    covered = np.zeros_like(free)
    for dr in (0, 1):
        for dc in (0, 1):
            covered[dr:dr + block.shape[0], dc:dc + block.shape[1]] |= block
    return bool((covered | ~free).all())


def test_dense_presets_draw_their_layouts():
    """Dense presets: random 20x20 with 48/64 robots, a 2-wide maze, a ~1,500-cell warehouse."""
    sizes = {PRESETS[p].num_agents for p in DENSE if PRESETS[p].map == "random"}
    assert sizes == {48, 64}
    for name in DENSE:
        preset = PRESETS[name]
        cases = generate_cases(name, 3, seed=5)
        assert cases == generate_cases(name, 3, seed=5)
        for case in cases:
            validate_case(case)
            grid = case.gmap.grid
            assert grid.shape == (preset.height, preset.width)
            assert case.num_agents == preset.num_agents
            if preset.map == "maze2":
                assert _two_wide(grid) and (grid == 1).mean() > 0.3  # corridors, not a room
            if preset.map == "warehouse":
                assert 1400 <= grid.size <= 1600 and _two_wide(grid)
                # shelves: obstacle blocks of 2 rows x 4 columns, none touching another
                rows, cols = np.nonzero(grid)
                assert len(rows) % 8 == 0 and grid[0].sum() == 0 and grid[:, 0].sum() == 0
    mazes = [c.gmap.grid for c in generate_cases("dense_maze2_20x20_64", 3, seed=5)]
    assert not np.array_equal(mazes[0], mazes[1])  # a fresh maze per case


def test_generate_cases_is_reproducible_and_valid():
    cases = generate_cases("20x20_10", 8, seed=11)
    assert len(cases) == 8
    assert cases == generate_cases("20x20_10", 8, seed=11)
    assert cases != generate_cases("20x20_10", 8, seed=12)
    assert len({c.gmap.grid.tobytes() for c in cases}) == 8      # a fresh map each
    assert [c.name for c in cases[:2]] == ["20x20_10_0000", "20x20_10_0001"]
    for case in cases:
        assert case.num_agents == 10 and int(case.gmap.grid.sum()) == 40
        _assert_paper_rules(case)
        validate_case(case)


def test_a_smaller_count_gives_the_first_cases_of_a_bigger_one():
    assert generate_cases("28x28_20", 3, seed=7) == generate_cases("28x28_20", 5, seed=7)[:3]


def test_generate_cases_rejects_duplicates():
    # A 1x4 corridor with one agent has few distinct cases: all must differ.
    tiny = Preset("tiny", 1, 4, 1, 0.0, draws_per_case=10)
    cases = generate_cases(tiny, 12, seed=0)
    assert len({c.key() for c in cases}) == 12
    with pytest.raises(RuntimeError, match="distinct"):
        generate_cases(tiny, 13, seed=0)


def test_draw_distinct_cases_drops_repeats_and_stops_at_the_draw_budget():
    """Check repeats are redrawn, names follow the kept count, and the budget ends the loop."""
    gmap = GridMap(np.zeros((1, 4), dtype=np.uint8))
    pool = [((0, 0), (0, 3)), ((0, 0), (0, 3)), ((0, 1), (0, 2)), ((0, 0), (0, 3)),
            ((0, 3), (0, 0))]
    calls = []

    def draw(index):
        calls.append(index)
        start, goal = pool[len(calls) - 1]
        return Case(gmap, (start,), (goal,), f"c{index}")

    cases = draw_distinct_cases(draw, 3, 10)
    assert [(c.starts[0], c.goals[0], c.name) for c in cases] == [
        ((0, 0), (0, 3), "c0"), ((0, 1), (0, 2), "c1"), ((0, 3), (0, 0), "c2")]
    assert calls == [0, 1, 1, 2, 2]
    same = draw_distinct_cases(lambda i: Case(gmap, ((0, 0),), ((0, 1),), "x"), 2, 10)
    assert len(same) == 1
    budget = []
    draw_distinct_cases(lambda i: budget.append(i) or same[0], 4, 10)
    assert len(budget) == max_draws(4, 10) == 40
    with pytest.raises(InvalidCaseError):
        draw_distinct_cases(lambda i: Case(gmap, ((0, 0),), ((0, 0),)), 1, 10)


def test_unknown_preset():
    with pytest.raises(KeyError, match="unknown preset"):
        generate_cases("3x3_1", 1, 0)
