"""tools/wide_validation.py: which validation cases it takes, and bad input."""

import subprocess
import sys
from pathlib import Path

import numpy as np

TOOLS = Path(__file__).resolve().parent.parent / "tools"
sys.path.insert(0, str(TOOLS))

import wide_validation  # noqa: E402


def _solved_validation_cases(root):
    """``(map index, case index)`` of every solved validation case, read from the shards."""
    out = []
    for path in sorted((Path(root) / "maps").glob("*.npz")):
        shard = np.load(path)
        if str(shard["split"]) == "validation":
            out += [(int(shard["map_index"]), k) for k, s in enumerate(shard["status"])
                    if str(s) == "solved"]
    return out


def test_it_takes_every_nth_solved_validation_case_but_those_training_validates_on(data_dir):
    every_case = _solved_validation_cases(data_dir)
    assert len(every_case) >= 3
    taken = wide_validation.wide_cases(data_dir, every=1, skip=0)
    assert [c.map_key for c in taken] == [m for m, _ in every_case]
    assert len(wide_validation.wide_cases(data_dir, every=1, skip=1)) == len(every_case) - 1
    # Two validation cases: the first two (older runs) or the first and the last.
    left = [c.case.starts for c in wide_validation.wide_cases(data_dir, every=1, skip=2)]
    assert left == [c.case.starts for c in taken[2:-1]]
    per_map = {m: sum(1 for n, _ in every_case if n == m) for m, _ in every_case}
    halves = wide_validation.wide_cases(data_dir, every=2, skip=0)
    assert len(halves) == sum((n + 1) // 2 for n in per_map.values())


def test_bad_input_is_one_line_and_exit_2(data_dir, tmp_path):
    script = TOOLS / "wide_validation.py"
    for args, says in ((["--data", str(tmp_path), "x.pt"], "not a dataset folder"),
                       (["--data", str(data_dir), "--variant", "nope", "x.pt"],
                        "unknown variant 'nope'"),
                       (["--data", str(data_dir), str(tmp_path / "none.pt")],
                        "checkpoint not found")):
        done = subprocess.run([sys.executable, str(script), *args], capture_output=True,
                              text=True, timeout=120)
        assert done.returncode == 2 and says in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1
