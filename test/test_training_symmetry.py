"""Augmentation by the grid's symmetries: observations of a turned world are turned
observations, and actions turn the way cells do."""

import numpy as np
import pytest
import torch

from gatgs_ros.core.grid import DELTAS, GridMap
from gatgs_ros.policy.model import build_net
from gatgs_ros.policy.observation import (
    AGENTS, GOAL, OBSTACLES, build_observations, visible_neighbours,
)
from gatgs_ros.training import symmetry
from gatgs_ros.training.samples import make_batch
from gatgs_ros.settings import sim_settings, train_config
from gatgs_ros.training.train import TrainingData, train

SIM = sim_settings()


def _train(variant, data, out, overrides=None, **kwargs):
    """Train ``variant`` with the quick preset and ``overrides``, default sim settings, quietly."""
    kwargs.setdefault("log", lambda m: None)
    return train(variant, data, out, train_config("quick", overrides), SIM, **kwargs)


def _turn_cell(cell, k, shape):
    """Where cell ``(r, c)`` of a ``shape`` grid lands under symmetry ``k``, by formula.

    np.rot90 (one quarter, counter-clockwise) sends ``(r, c)`` of an ``H x W``
    array to ``(W - 1 - c, r)``; the mirror sends ``(r, c)`` to ``(r, W' - 1 - c)``.
    """
    (r, c), (h, w) = cell, shape
    for _ in range(k % 4):
        r, c, h, w = w - 1 - c, r, w, h
    if k >= 4:
        c = w - 1 - c
    return (r, c)


@pytest.mark.parametrize("k", range(8))
def test_actions_turn_like_cells(k):
    for action, (dr, dc) in enumerate(DELTAS):
        a, b = _turn_cell((5, 5), k, (11, 11)), _turn_cell((5 + dr, 5 + dc), k, (11, 11))
        assert DELTAS[symmetry.action_map(k)[action]] == (b[0] - a[0], b[1] - a[1])


@pytest.mark.parametrize("k", range(8))
def test_observations_of_a_turned_world_are_turned_observations(k):
    rng = np.random.default_rng(k)
    grid = (rng.random((13, 17)) < 0.2).astype(np.uint8)
    free = [tuple(map(int, c)) for c in np.argwhere(grid == 0)]
    picks = rng.choice(len(free), 8, replace=False)
    positions, goals = [free[i] for i in picks[:4]], [free[i] for i in picks[4:]]
    fov = (7, 7)

    def observe(g, pos, gls):
        return build_observations(GridMap(g), pos, gls, [None] * len(pos),
                                  visible_neighbours(pos, fov), fov, use_path_channel=False)

    turned_grid = symmetry.transform(grid, k)
    turned = observe(turned_grid.copy(), [_turn_cell(p, k, grid.shape) for p in positions],
                     [_turn_cell(g, k, grid.shape) for g in goals])
    want = symmetry.transform(observe(grid, positions, goals), k)
    for channel in (OBSTACLES, GOAL, AGENTS):
        assert np.array_equal(turned[:, channel], want[:, channel]), channel


def test_a_non_square_view_keeps_the_four_shape_keeping_symmetries():
    assert symmetry.allowed((7, 7)) == tuple(range(8))
    assert len(symmetry.allowed((5, 7))) == 4
    for k in symmetry.allowed((5, 7)):
        assert symmetry.transform(np.zeros((5, 7)), k).shape == (5, 7)


def test_a_turned_batch_holds_turned_pictures_and_relabelled_targets(data_dir):
    data = TrainingData(data_dir, "gat_g")
    net = build_net(data.variant.architecture(), 0)
    steps = np.arange(6)
    turns = np.array([0, 1, 2, 3, 5, 7])
    plain = make_batch(data.samples, steps, net)
    turned = make_batch(data.samples, steps, net, turns=turns)
    m = data.samples.frozen()["obs"].shape[1]
    for q, k in enumerate(turns):
        rows = slice(q * m, (q + 1) * m)
        assert torch.equal(turned.obs[rows], torch.from_numpy(
            symmetry.transform(plain.obs[rows].numpy(), int(k)).copy()))
        assert torch.equal(turned.target[rows],
                           torch.from_numpy(symmetry.action_map(int(k))[plain.target[rows]]))
    assert torch.equal(turned.neighbours, plain.neighbours)


def test_augmented_training_runs_and_is_part_of_the_runs_identity(data_dir, tmp_path):
    out = tmp_path / "aug"
    settings = {"progress": False, "epochs": 1, "augment": "symmetries"}
    result = _train("gat_gs", data_dir, out, settings)
    assert result["epoch"] == 1
    with pytest.raises(ValueError, match="another training"):
        _train("gat_gs", data_dir, out, {"progress": False, "epochs": 2}, resume=True)
    with pytest.raises(ValueError, match="augment must be one of"):
        _train("gat_gs", data_dir, tmp_path / "x", {"augment": "mirror"})
