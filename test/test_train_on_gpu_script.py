"""tools/train_on_gpu.sh: bad input and a machine without CUDA are one line and exit 2."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

SCRIPT = Path(__file__).resolve().parent.parent / "tools" / "train_on_gpu.sh"


def _run(*args):
    env = {**os.environ, "PYTHON": sys.executable}
    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True,
                          env=env, timeout=60)


@pytest.mark.parametrize("args, says", [
    (["--minutes", "soon"], "--minutes must be a positive number"),
    (["--colour", "red"], "unknown option --colour"),
    (["--run", "/nonexistent/run"], "holds no run"),
])
def test_bad_options_are_one_line_and_exit_2(args, says):
    done = _run(*args)
    assert done.returncode == 2 and says in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")
def test_without_cuda_it_stops_before_any_work(tmp_path):
    done = _run("--out", str(tmp_path / "run"))
    assert done.returncode == 2 and "no CUDA device" in done.stderr
    assert not (tmp_path / "run").exists()
