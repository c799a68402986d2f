"""The cost convention of metrics.py on small hand-made paths."""

import math
import random

import numpy as np
import pytest

from gatgs_ros.core.metrics import (
    arrival_steps, flowtime, flowtime_variation, makespan, pad_paths, percentile, success,
    trim_paths)

GOALS = [(0, 2), (1, 1), (2, 2)]
PATHS = [
    [(0, 0), (0, 1), (0, 2), (0, 2)],           # arrives at 2, then waits
    [(1, 1), (1, 0), (1, 1)],                    # starts on its goal, leaves, returns: 2
    [(2, 0), (2, 1)],                            # never reaches (2, 2)
]


def test_arrival_steps():
    assert arrival_steps(PATHS, GOALS) == [2, 2, None]
    assert arrival_steps([[(1, 1), (1, 1)]], [(1, 1)]) == [0]


def test_an_unfinished_agent_costs_the_horizon():
    horizon = max(len(p) for p in PATHS) - 1
    assert makespan(PATHS, GOALS) == horizon == 3
    assert flowtime(PATHS, GOALS) == 2 + 2 + horizon
    assert not success(PATHS, GOALS)


def test_finished_paths():
    paths = PATHS[:2]
    assert makespan(paths, GOALS[:2]) == 2
    assert flowtime(paths, GOALS[:2]) == 4
    assert success(paths, GOALS[:2])


def test_flowtime_variation():
    assert flowtime_variation(110, 100) == pytest.approx(0.1)
    assert flowtime_variation(100, 100) == 0.0
    assert flowtime_variation(0, 0) == 0.0
    assert math.isinf(flowtime_variation(3, 0))
    with pytest.raises(ValueError):
        flowtime_variation(-1, 10)


def test_pad_and_trim():
    padded = pad_paths(PATHS)
    assert [len(p) for p in padded] == [4, 4, 4]
    assert padded[2][-1] == (2, 1)
    assert len(pad_paths(PATHS, 6)[0]) == 6
    with pytest.raises(ValueError):
        pad_paths(PATHS, 2)
    trimmed = trim_paths(padded, GOALS)
    assert trimmed[0] == [(0, 0), (0, 1), (0, 2)]
    assert trimmed[1] == PATHS[1]
    assert trimmed[2] == padded[2]        # unfinished: unchanged
    assert flowtime(trimmed, GOALS) == flowtime(padded, GOALS)


def test_mismatched_lengths():
    with pytest.raises(ValueError):
        arrival_steps(PATHS, GOALS[:2])


def test_percentile_is_the_nearest_rank():
    """Check percentile against numpy's inverted-CDF quantile and hand-worked ranks."""
    rng = random.Random(3)
    for n in range(1, 60):
        values = [rng.uniform(0, 10) for _ in range(n)]
        for fraction in (0.01, 0.1, 0.25, 0.5, 0.9, 0.95, 0.99, 1.0, 1 / 3, 0.07):
            expected = float(np.quantile(values, fraction, method="inverted_cdf"))
            assert percentile(values, fraction) == expected, (n, fraction)
    # p95 of 1..20 is the 19th value, of 1..10 the 10th (ceil(9.5)), p50 of 1..4 the 2nd.
    assert percentile(list(range(20, 0, -1)), 0.95) == 19
    assert percentile(range(1, 11), 0.95) == 10
    assert percentile([4, 1, 3, 2], 0.5) == 2
    assert percentile([7.5], 0.01) == 7.5
    assert percentile([], 0.95) is None
    for fraction in (0, -0.1, 1.5):
        with pytest.raises(ValueError):
            percentile([1.0], fraction)
