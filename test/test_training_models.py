"""The shipped models (models/<weights>.pt): they load as their variants and solve an easy case."""

from pathlib import Path

import numpy as np
import pytest

from gatgs_ros.config import load_config, share_dir
from gatgs_ros.core.cases import Case
from gatgs_ros.core.grid import GridMap
from gatgs_ros.policy.api import Policy
from gatgs_ros.policy.simulator import simulate
from gatgs_ros.policy.variants import load_variant, variant_names

MODELS = share_dir() / load_config("policy")["eval"]["models_dir"]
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
    episode = simulate(_easy_case(), policy, time_limit=EASY_LIMIT)
    assert episode.success, (variant, episode.paths)


def test_the_default_models_folder_is_the_shipped_one():
    assert MODELS.resolve() == REPO_MODELS.resolve() or (MODELS / "gat_gs.pt").is_file()
