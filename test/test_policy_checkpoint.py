"""Checkpoints and ``gatgs eval``."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from gatgs_ros.cli.main import main
from gatgs_ros.policy.api import Policy
from gatgs_ros.config import config_dir
from gatgs_ros.policy.checkpoint import (
    CheckpointError, load_checkpoint, save_checkpoint, shipped_model_path)
from gatgs_ros.settings import load_variant, variant_names

torch.set_num_threads(1)


def test_round_trip_and_shared_weights(tmp_path):
    """Check a saved net loads to the same engine, also for a variant sharing its weights."""
    policy = Policy.untrained("gat_gs", seed=4, gain=4.0)
    path = save_checkpoint(tmp_path / "gat_gs.pt", policy.net, "gat_gs", {"note": "test"})
    net, data = load_checkpoint(path, "gat_gs_nos")
    assert data["variant"] == "gat_gs" and data["meta"] == {"note": "test"}
    for a, b in zip(net.state_dict().values(), policy.net.state_dict().values()):
        assert torch.equal(a, b)
    loaded = Policy.load(path)
    assert loaded.variant.name == "gat_gs"
    obs = (torch.rand(5, 4, 7, 7) < 0.3).double()
    assert np.array_equal(loaded.embed(obs), policy.embed(obs))


def test_shipped_model_path():
    """Check every variant's shipped checkpoint is <share>/models/<weights>.pt and loads."""
    models = config_dir().parent / "models"
    for name in variant_names():
        weights = load_variant(name).weights
        path = shipped_model_path(weights)
        assert path == models / f"{weights}.pt"
        assert path.is_file(), path
        load_checkpoint(path, name)
    assert shipped_model_path("gnn", "/tmp/x") == Path("/tmp/x/gnn.pt")


def test_mismatch_missing_and_corrupt(tmp_path):
    """Check a wrong variant, a missing file and garbage each give a CheckpointError."""
    path = save_checkpoint(tmp_path / "gat_gs.pt", Policy.untrained("gat_gs").net, "gat_gs")
    with pytest.raises(CheckpointError, match="does not fit variant gnn"):
        load_checkpoint(path, "gnn")
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read"):
        load_checkpoint(bad)


def test_eval_cli(tmp_path, capsys):
    """Check ``gatgs eval`` scores variants, writes JSON lines, and refuses bad input."""
    cases = tmp_path / "cases"
    assert main(["cases", "--preset", "20x20_10", "--count", "2", "--seed", "3",
                 "--out", str(cases)]) == 0
    out = tmp_path / "res.jsonl"
    assert main(["eval", "--cases", str(cases), "--variants", "gat_gs,gat_g", "--untrained",
                 "--seed", "1", "--gain", "8", "--out", str(out), "--no-progress"]) == 0
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert [(r["case"], r["variant"]) for r in lines] == [
        ("case_0000", "gat_gs"), ("case_0000", "gat_g"),
        ("case_0001", "gat_gs"), ("case_0001", "gat_g")]
    for r in lines:
        assert {"success", "makespan", "flowtime", "comm_frequency", "paths", "modes",
                "expert_makespan", "flowtime_variation"} <= set(r)
    printed = capsys.readouterr().out
    assert "gat_gs" in printed and "success" in printed
    ckpt = save_checkpoint(tmp_path / "m" / "gat_gs.pt", Policy.untrained("gat_gs").net,
                           "gat_gs")
    assert main(["eval", "--cases", str(cases), "--variants", "gat_gs,gat_gs_nos",
                 "--model", str(ckpt.parent), "--limit", "1", "--no-progress"]) == 0
    assert main(["eval", "--cases", str(cases), "--variants", "gnn",
                 "--model", str(ckpt), "--no-progress"]) == 2  # architecture mismatch
    assert main(["eval", "--cases", str(cases), "--variants", "nope", "--untrained"]) == 2
    assert main(["eval", "--cases", str(tmp_path / "none"), "--untrained"]) == 2
    assert main(["eval", "--cases", str(cases), "--variants", "gat_gs",
                 "--model", str(tmp_path / "empty")]) == 2


def test_one_resolver_finds_every_model_file(tmp_path):
    """A file, a folder of <weights>.pt, or the shipped model; a missing one named."""
    from gatgs_ros.policy.checkpoint import (
        ModelNotFound, resolve_model_file, shipped_models_dir)

    assert resolve_model_file("gat_gs_nos") == shipped_models_dir() / "gat_gs.pt"
    own = tmp_path / "mine.pt"
    own.write_bytes(b"x")
    assert resolve_model_file("gat_g", own) == own
    (tmp_path / "gat_g.pt").write_bytes(b"x")
    assert resolve_model_file("gat_gq", tmp_path) == tmp_path / "gat_g.pt"  # GAT-G's weights
    with pytest.raises(ModelNotFound,
                       match=r"model file not found: .*gat_gs\.pt \(variant gat_gs\)"):
        resolve_model_file("gat_gs", tmp_path)
