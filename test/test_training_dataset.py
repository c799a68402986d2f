"""Expert datasets: round trip, determinism, resumption, unsolved cases, split by map."""

import numpy as np
import pytest

from gatgs_ros.core.shielding import apply_actions
from gatgs_ros.core.validate import validate_paths
from gatgs_ros.settings import dataset_config, expert_settings
from gatgs_ros.training import dataset as ds

TINY = {"maps": 4, "cases_per_map": 3}
ECBS = expert_settings().ecbs


def _cfg(**extra):
    return dataset_config("quick", {**TINY, **extra})


def test_round_trip_expert_actions_replay_the_paths(tmp_path):
    summary = ds.generate(tmp_path, _cfg(), ECBS, workers=1, progress=False)
    assert sum(summary[s]["cases"] for s in ds.SPLITS) == 12
    for shard in ds.iter_shards(tmp_path):
        for k in shard.solved():
            paths, actions = shard.expert_paths(k), shard.expert_actions(k)
            case = shard.case(k)
            assert [tuple(c) for c in paths[0].tolist()] == list(case.starts)
            assert [tuple(c) for c in paths[-1].tolist()] == list(case.goals)
            cells = [tuple(c) for c in paths[0].tolist()]
            for t in range(actions.shape[0]):
                cells = apply_actions(cells, actions[t].tolist())
                assert cells == [tuple(c) for c in paths[t + 1].tolist()]
            validate_paths(case.gmap, [[tuple(c) for c in paths[:, i].tolist()]
                                       for i in range(paths.shape[1])], case.starts)


def test_split_is_by_map_and_deterministic_for_any_worker_count(tmp_path):
    a = ds.generate(tmp_path / "a", _cfg(), ECBS, workers=1, progress=False)
    b = ds.generate(tmp_path / "b", _cfg(), ECBS, workers=2, progress=False)
    assert {s: a[s] for s in ds.SPLITS} == {s: b[s] for s in ds.SPLITS}
    assert [a[s]["maps"] for s in ds.SPLITS] == [2, 1, 1]
    for x, y in zip(ds.iter_shards(tmp_path / "a"), ds.iter_shards(tmp_path / "b")):
        assert x.split == y.split
        assert np.array_equal(x.gmap.grid, y.gmap.grid)
        assert np.array_equal(x.paths, y.paths) and np.array_equal(x.starts, y.starts)


def test_resumption_skips_solved_maps(tmp_path, monkeypatch):
    ds.generate(tmp_path, _cfg(), ECBS, workers=1, progress=False)
    (tmp_path / ds.MAPS_DIR / ds.SHARD_FORMAT.format(index=2)).unlink()
    calls = []
    real = ds.solve_case
    monkeypatch.setattr(ds, "solve_case", lambda *a: calls.append(a) or real(*a))
    summary = ds.generate(tmp_path, _cfg(), ECBS, workers=1, progress=False)
    assert summary["solved_this_run"] == 1 and summary["skipped_existing_maps"] == 3
    assert len(calls) == TINY["cases_per_map"]
    assert sum(summary[s]["cases"] for s in ds.SPLITS) == 12


def test_other_settings_in_the_same_folder_are_an_error(tmp_path):
    ds.generate(tmp_path, _cfg(), ECBS, workers=1, progress=False)
    with pytest.raises(ds.DatasetError, match="seed"):
        ds.generate(tmp_path, _cfg(seed=1), ECBS, workers=1, progress=False)


def test_unsolved_cases_are_counted_not_dropped(tmp_path, monkeypatch):
    real = ds.solve_case
    monkeypatch.setattr(ds, "solve_case", lambda case, *a: (
        ("time_limit", None) if case.name.endswith("case001") else real(case, *a)))
    summary = ds.generate(tmp_path, _cfg(), ECBS, workers=1, progress=False)
    assert sum(sum(summary[s]["unsolved"].values()) for s in ds.SPLITS) == 4
    assert sum(summary[s]["cases"] for s in ds.SPLITS) == 12
    shard = next(ds.iter_shards(tmp_path))
    assert list(shard.status) == ["solved", "time_limit", "solved"]
    assert shard.solved() == [0, 2]


def test_missing_and_corrupt_folders_are_clear_errors(tmp_path):
    with pytest.raises(ds.DatasetError, match="not a dataset folder"):
        list(ds.iter_shards(tmp_path))
    ds.generate(tmp_path, _cfg(), ECBS, workers=1, progress=False)
    (tmp_path / ds.MAPS_DIR / ds.SHARD_FORMAT.format(index=0)).write_bytes(b"junk")
    with pytest.raises(ds.DatasetError, match="cannot read"):
        list(ds.iter_shards(tmp_path))
