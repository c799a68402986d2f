"""Torch-free exports: the same decisions as the checkpoint, no torch, stale files refused."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gatgs_ros.cli.main import main
from gatgs_ros.core.cases import random_case, random_map
from gatgs_ros.policy.api import Policy
from gatgs_ros.policy.checkpoint import CheckpointError, file_sha256
from gatgs_ros.policy.export import export_checkpoint, load_export
from gatgs_ros.policy.simulator import simulate
from gatgs_ros.settings import sim_settings

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ros_support import model_for_tests, without_torch  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SIM = sim_settings()


def _case(seed=3):
    rng = np.random.default_rng(seed)
    return random_case(random_map(10, 10, 0.1, rng), 6, rng, name="export")


def _run(policy, case):
    res = simulate(case, policy, time_limit=25, settings=SIM)
    return res.paths, res.transfers, res.modes


@pytest.mark.parametrize("variant", ["gat_gs", "magat_b", "gnn"])  # the three aggregators
def test_an_export_decides_like_its_checkpoint(variant, tmp_path):
    """Check paths, transfers and modes of an episode equal the checkpoint's, bit for bit."""
    model = model_for_tests(tmp_path, variant)
    export = export_checkpoint(model)
    assert export == model.with_suffix(".npz")
    torch_free = Policy.load(export, variant)
    assert torch_free.net is None
    paths, transfers, modes = _run(torch_free, _case())
    assert (paths, transfers, modes) == _run(Policy.load(model, variant), _case())
    assert sum(map(sum, transfers)) > 0  # the exchange ran
    spec, meta = load_export(export)
    assert meta["variant"] == variant and meta["source_sha256"] == file_sha256(model)
    assert all(a.dtype == np.float64 for a in spec.arrays.values())


def test_the_shipped_exports_are_of_the_shipped_checkpoints():
    exports = sorted((REPO / "models").glob("*.npz"))
    assert REPO / "models" / "gat_gs.npz" in exports
    for export in exports:
        load_export(export, source=export.with_suffix(".pt"))


def test_a_torch_free_process_decides_the_same_without_torch(tmp_path):
    """Check a process that cannot import torch loads the shipped export and matches torch."""
    script = (
        "import json, sys\n"
        "from gatgs_ros.core.cases import random_case, random_map\n"
        "from gatgs_ros.policy.api import Policy\n"
        "from gatgs_ros.policy.simulator import simulate\n"
        "from gatgs_ros.settings import sim_settings\n"
        "import numpy as np\n"
        "rng = np.random.default_rng(3)\n"
        "case = random_case(random_map(10, 10, 0.1, rng), 6, rng, name='export')\n"
        "res = simulate(case, Policy.load(sys.argv[1]), time_limit=25,"
        " settings=sim_settings())\n"
        "assert 'torch' not in sys.modules\n"
        "print(json.dumps([res.paths, res.transfers]))\n")
    done = subprocess.run([sys.executable, "-c", script, str(REPO / "models" / "gat_gs.npz")],
                          capture_output=True, text=True, env=without_torch(tmp_path),
                          timeout=120)
    assert done.returncode == 0, done.stderr
    paths, transfers = json.loads(done.stdout)
    expected = simulate(_case(), Policy.load(REPO / "models" / "gat_gs.pt"), time_limit=25,
                        settings=SIM)
    assert paths == [[list(c) for c in p] for p in expected.paths]
    assert transfers == expected.transfers


def test_bad_or_stale_exports_are_one_clear_error(tmp_path):
    model = model_for_tests(tmp_path, "gat_gs")
    export = export_checkpoint(model, tmp_path / "out" / "gat_gs.npz")
    with pytest.raises(CheckpointError, match="does not fit variant gnn"):
        load_export(export, "gnn")
    other = model_for_tests(tmp_path / "other", "gat_gs")
    other.write_bytes(other.read_bytes() + b"\0")  # other bytes than the export's source
    with pytest.raises(CheckpointError, match="exported from another"):
        load_export(export, source=other)
    np.savez(tmp_path / "foreign.npz", x=np.zeros(3))
    with pytest.raises(CheckpointError, match="not a gatgs_ros policy export"):
        load_export(tmp_path / "foreign.npz")
    (tmp_path / "corrupt.npz").write_bytes(b"not a zip")
    with pytest.raises(CheckpointError, match="cannot read export"):
        Policy.load(tmp_path / "corrupt.npz")


def test_export_cli(tmp_path, capsys):
    model = model_for_tests(tmp_path, "gat_g")
    assert main(["export", str(model)]) == 0
    assert "gat_g_test.npz" in capsys.readouterr().out
    assert load_export(model.with_suffix(".npz"), "gat_g")[1]["variant"] == "gat_g"
    for argv in (["export", str(tmp_path / "nope.pt")],
                 ["export", str(model), str(model), "--out", str(tmp_path / "x.npz")],
                 ["export", str(model), "--out", str(tmp_path / "x.pt")]):
        assert main(argv) == 2
        assert capsys.readouterr().err.count("\n") == 1
