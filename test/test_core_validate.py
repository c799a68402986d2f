"""The validator names the first broken rule on hand-made paths, one test per kind."""

import numpy as np
import pytest

from gatgs_ros.core.grid import GridMap
from gatgs_ros.core.validate import (
    InvalidSolutionError, Violation, first_violation, validate_paths)

# 3x4, one obstacle at (1, 1).
GMAP = GridMap(np.array([[0, 0, 0, 0],
                         [0, 1, 0, 0],
                         [0, 0, 0, 0]], dtype=np.uint8))


def test_valid_paths_have_no_violation():
    paths = [[(0, 0), (0, 1), (0, 2)], [(2, 0), (2, 1)]]
    assert first_violation(GMAP, paths, starts=[(0, 0), (2, 0)], goals=[(0, 2), (2, 1)]) is None
    validate_paths(GMAP, paths)


def test_following_into_a_cell_being_left_is_allowed():
    paths = [[(0, 0), (0, 1), (0, 2)], [(0, 1), (0, 2), (0, 3)]]
    assert first_violation(GMAP, paths) is None


def test_vertex_conflict():
    paths = [[(0, 0), (0, 1)], [(0, 2), (0, 1)]]
    assert first_violation(GMAP, paths) == Violation("vertex", 0, 1, (0, 1), 1)


def test_vertex_conflict_with_an_agent_waiting_at_its_path_end():
    # Agent 0 stops at (0, 1) at t=1 and stays; agent 1 arrives there at t=4.
    paths = [[(0, 0), (0, 1)], [(2, 0), (2, 1)],
             [(2, 3), (2, 2), (1, 2), (0, 2), (0, 1)]]
    assert first_violation(GMAP, paths) == Violation("vertex", 0, 4, (0, 1), 2)


def test_edge_conflict_is_a_swap():
    paths = [[(0, 0), (0, 1)], [(0, 1), (0, 0)]]
    violation = first_violation(GMAP, paths)
    assert (violation.kind, violation.time, {violation.agent, violation.other}) == \
        ("edge", 1, {0, 1})
    assert violation.agent == 0 and violation.cell == (0, 1)


def test_obstacle():
    assert first_violation(GMAP, [[(0, 1), (1, 1)]]) == Violation("obstacle", 0, 1, (1, 1))


def test_off_map():
    assert first_violation(GMAP, [[(0, 3), (0, 4)]]) == Violation("off_map", 0, 1, (0, 4))
    assert first_violation(GMAP, [[(-1, 0)]]) == Violation("off_map", 0, 0, (-1, 0))


def test_jump():
    assert first_violation(GMAP, [[(0, 0), (0, 2)]]) == Violation("jump", 0, 1, (0, 2))
    assert first_violation(GMAP, [[(0, 0), (1, 0), (2, 1)]]).kind == "jump"


def test_start_and_goal():
    paths = [[(0, 0), (0, 1)]]
    assert first_violation(GMAP, paths, starts=[(2, 0)]) == Violation("start", 0, 0, (0, 0))
    assert first_violation(GMAP, paths, goals=[(0, 2)]) == Violation("goal", 0, 1, (0, 1))


def test_the_earliest_violation_wins():
    # An obstacle at t=2 for agent 1, a vertex conflict at t=1 between 0 and 2.
    paths = [[(0, 0), (0, 1)], [(2, 0), (2, 1), (1, 1)], [(0, 2), (0, 1)]]
    assert first_violation(GMAP, paths).kind == "vertex"


def test_validate_paths_raises_with_the_violation():
    with pytest.raises(InvalidSolutionError) as err:
        validate_paths(GMAP, [[(0, 0), (0, 1)], [(0, 2), (0, 1)]])
    assert err.value.violation.kind == "vertex"
    assert "agents 0 and 1" in str(err.value) and "(0, 1)" in str(err.value)


def test_every_violation_reads_well():
    for kind in ("vertex", "edge", "obstacle", "off_map", "jump", "start", "goal"):
        text = str(Violation(kind, 2, 5, (3, 4), 1))
        assert "agent" in text and "t=5" in text and "(3, 4)" in text


def test_malformed_input():
    with pytest.raises(ValueError, match="empty"):
        first_violation(GMAP, [[]])
    with pytest.raises(ValueError, match="starts"):
        first_violation(GMAP, [[(0, 0)]], starts=[(0, 0), (0, 1)])
