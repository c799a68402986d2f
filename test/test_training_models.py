"""The shipped models (models/<weights>.pt): they load as their variants and solve an easy case."""

from pathlib import Path

import numpy as np
import pytest
import torch

from gatgs_ros.config import config_dir
from gatgs_ros.core.cases import Case
from gatgs_ros.presets import generate_cases
from gatgs_ros.core.grid import GridMap
from gatgs_ros.core.shielding import apply_actions
from gatgs_ros.policy.api import Planner, Policy
from gatgs_ros.policy.checkpoint import shipped_model_path, shipped_models_dir
from gatgs_ros.policy.selection import counterfactual_observations
from gatgs_ros.policy.simulator import simulate
from gatgs_ros.settings import load_variant, sim_settings, variant_names

torch.set_num_threads(1)

MODELS = shipped_models_dir()
SIM = sim_settings()
REPO_MODELS = Path(__file__).resolve().parent.parent / "models"
# Size limit of a shipped checkpoint (the issue: well under 5 MB).
MAX_BYTES = 1 << 20
# 3x the 7-step makespan of the easy case (the time limit rule of section 5.3).
EASY_LIMIT = 21


def _easy_case() -> Case:
    """Three agents on an open 10x10 map, one lane each: nothing to negotiate."""
    grid = np.zeros((10, 10), dtype=np.uint8)
    starts = ((1, 1), (5, 1), (8, 1))
    goals = ((1, 8), (5, 8), (8, 8))
    return Case(GridMap(grid), starts, goals, name="easy_lanes")


def _shipped():
    out = []
    for name in variant_names():
        path = REPO_MODELS / f"{load_variant(name).weights}.pt"
        if path.is_file():
            out.append(name)
    return out


def test_gat_gs_is_shipped_and_small():
    assert (REPO_MODELS / "gat_gs.pt").is_file()
    for path in REPO_MODELS.glob("*.pt"):
        assert path.stat().st_size < MAX_BYTES, path


@pytest.mark.parametrize("variant", _shipped())
def test_shipped_model_loads_and_solves_an_easy_case(variant):
    policy = Policy.load(REPO_MODELS / f"{load_variant(variant).weights}.pt", variant)
    episode = simulate(_easy_case(), policy, time_limit=EASY_LIMIT, settings=SIM)
    assert episode.success, (variant, episode.paths)


def test_the_default_models_folder_is_the_shipped_one():
    """Check the checkpoint every tool loads by default is the repository's, byte for byte."""
    assert MODELS == config_dir().parent / "models"
    for variant in variant_names():
        weights = load_variant(variant).weights
        assert shipped_model_path(weights).read_bytes() == \
            (REPO_MODELS / f"{weights}.pt").read_bytes(), variant


def _decisions(policy, case, max_steps):
    """Roll ``policy`` out on ``case``; per step what its agents saw, heard and chose.

    Returns ``(obs [N, 4, h, w], neighbours [N, M] (-1: none), deciding [N],
    actions [N], selection_obs)``: the observations, the request sets ``S_i``
    as rows into the step's agents, who decided by the net, the engine's
    actions, and the observations the counterfactual test embedded.
    """
    planner = Planner(policy, case.gmap, case.goals, SIM.shielding)
    positions, out = list(case.starts), []
    for _ in range(max_steps):
        if positions == list(case.goals):
            break
        step = planner.step(positions)
        brains = planner.brains
        width = max(1, max(len(b.requests) for b in brains))
        rows = np.full((len(brains), width), -1, dtype=np.int64)
        for i, b in enumerate(brains):
            rows[i, :len(b.requests)] = b.requests
        selection = [b.obs[None] for b in brains] + [
            counterfactual_observations(b.obs, b.candidates, policy.variant.fov)
            for b in brains if b.candidates]
        out.append((np.stack([b.obs for b in brains]), rows,
                    np.array([b.logits is not None for b in brains]),
                    np.array(step.proposed), np.concatenate(selection)))
        positions = apply_actions(positions, step.actions)
    return out


@pytest.mark.parametrize("variant", _shipped())
def test_torch_and_the_exact_engine_agree_on_every_action(variant):
    """Check a shipped checkpoint decides alike in torch and in the engine on real states.

    The states are the variant's own rollouts on generated cases: each deciding
    agent's action from torch (float32, its request set as the neighbours) must
    be the engine's, and so must every temporary action of the counterfactual
    test (GAT variants: the MLP on the CNN feature alone).
    """
    policy = Policy.load(REPO_MODELS / f"{load_variant(variant).weights}.pt", variant)
    decided = selected = 0
    for case in generate_cases("20x20_10", 2, seed=5):
        for obs, rows, deciding, actions, selection in _decisions(policy, case, 40):
            with torch.no_grad():
                logits = policy.net(torch.from_numpy(obs).float(), torch.from_numpy(rows))
            want = logits.argmax(1).numpy()
            assert np.array_equal(want[deciding], actions[deciding]), (variant, case.name)
            decided += int(deciding.sum())
            if policy.variant.aggregator == "gat":
                with torch.no_grad():
                    skip = policy.net.skip_logits(policy.net.cnn(
                        torch.from_numpy(selection).float())).argmax(1).numpy()
                assert np.array_equal(skip, policy.skip_actions(policy.embed(selection)))
                selected += len(selection)
    assert decided > 100
    assert selected > decided or policy.variant.aggregator != "gat"


def test_every_shipped_checkpoint_is_some_variant_s():
    """Check the agreement test above covers every file in models/."""
    weights = {load_variant(v).weights for v in _shipped()}
    assert {p.stem for p in REPO_MODELS.glob("*.pt")} == weights
