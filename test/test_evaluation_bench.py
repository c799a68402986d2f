"""A tiny end-to-end ``gatgs bench`` (one preset, two cases, untrained models): outputs, resume."""

import csv
import json

import pytest

from gatgs_ros.cli.main import EXIT_BAD_INPUT, EXIT_OK, main
from gatgs_ros.config import load_config
from gatgs_ros.evaluation.bench import (
    BenchError, BenchSpec, model_specs, resolve_presets, run_bench,
)
from gatgs_ros.evaluation.store import read_jsonl
from gatgs_ros.settings import sim_settings

BENCH, SIM = load_config("bench"), sim_settings()
PRESET = "20x20_10"
CASES = 2
# Untrained policies never arrive, so every episode runs to its limit: a factor of 1
# instead of the default 3 keeps the test short (the default is checked on its own).
FACTOR = 1.0
TIMES = ("wall_time", "cpu_time")


def _spec(out, **kw):
    settings = dict(presets=[PRESET], cases=CASES, seed=0, workers=1, untrained=True,
                    progress=False, time_limit_factor=FACTOR, shields=["idle"])
    settings.update(kw)
    return BenchSpec.from_config(out, BENCH, SIM, **settings)


def _rows(spec):
    """The rows a bench of both shields has: methods (idle), methods+pibt, the baseline."""
    return spec.methods + [f"{m}+pibt" for m in spec.methods] + ["pibt"]


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    spec = _spec(out, shields=["idle", "pibt"])
    return spec, run_bench(spec)


def _lines(path):
    return path.read_text().splitlines()


def _without_wall(records):
    return sorted((json.dumps({k: v for k, v in r.items() if k not in TIMES},
                              sort_keys=True) for r in records))


def test_every_output_is_written(bench):
    spec, result = bench
    files = spec.config["files"]
    for name in ("manifest", "experts", "cases", "episodes", "summary", "table2", "report",
                 "fig7"):
        assert spec.file(name).stat().st_size > 0, name
    for panel in files["fig7_panels"].values():
        assert (spec.out / panel).stat().st_size > 0
    assert result.ran == CASES * len(_rows(spec)) and result.skipped == 0


def test_records_cover_every_method_and_case(bench):
    spec, _ = bench
    records = list(read_jsonl(spec.file("cases")))
    keys = {(r["method"], r["index"]) for r in records}
    assert keys == {(m, i) for m in [spec.expert] + _rows(spec) for i in range(CASES)}
    for r in records:
        if r["method"] != spec.expert:
            assert r["time_limit"] == FACTOR * r["expert_makespan"]
        if r["method"] in spec.methods:
            assert r["model"] == "untrained:0"
        elif r["method"].endswith("+pibt"):
            sh = load_config("sim")["shielding"]
            assert r["model"] == (f"untrained:0|pibt:{sh['preferences']}:"
                                  f"T={sh['temperature']:g}:seed={sh['seed']}:"
                                  f"w={sh['distance_weight']:g}"
                                  + (":swap" if sh["swap"] else "")
                                  + (":hind" if sh["hindrance"] else ""))
    with spec.file("summary").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["method"] for r in rows] == [spec.expert] + _rows(spec)
    labels = {r["method"]: r["label"] for r in rows}
    assert labels["gat_gs"] == "GAT-GS" and labels["gat_gs+pibt"] == "GAT-GS + CS-PIBT"
    assert labels["pibt"].startswith("PIBT")
    assert all(r["cases"] == str(CASES) for r in rows)
    assert json.loads(spec.file("manifest").read_text())["untrained"] is True


def test_rerun_skips_finished_records(bench):
    spec, first = bench
    before = {n: _lines(spec.file(n)) for n in ("experts", "cases", "episodes")}
    again = run_bench(spec)
    assert again.ran == 0 and again.skipped == first.ran
    assert {n: _lines(spec.file(n)) for n in before} == before
    assert [s.as_dict() for s in again.summaries] == [s.as_dict() for s in first.summaries]


def test_defaults_come_from_the_config(tmp_path):
    spec = BenchSpec.from_config(tmp_path, BENCH, SIM)
    assert (spec.cases, spec.seed, spec.time_limit_factor) == (100, 0, 3.0)
    assert spec.methods == ["gat_gs", "gat_s", "gat_g", "gat_gs_nos", "gat_gq", "gnn", "magat_b"]
    assert spec.shields == ["idle", "pibt"]
    assert len(spec.presets) == 13


def test_shield_rows_differ_and_the_baseline_reaches_goals(bench):
    """The same weights under idle and pibt give different episodes; the PIBT baseline
    (no learning) reaches goals that the untrained idle rows never reach."""
    spec, _ = bench
    records = {(r["method"], r["index"]): r for r in read_jsonl(spec.file("cases"))}
    assert any(records[("gat_gs", i)]["flowtime"] != records[("gat_gs+pibt", i)]["flowtime"]
               for i in range(CASES))
    assert all(records[("pibt", i)]["arrived"] > records[("gat_gs", i)]["arrived"]
               for i in range(CASES))
    assert all(records[("pibt", i)]["comm_frequency"] == 0 for i in range(CASES))
    report_text = spec.file("report").read_text()
    assert "## Against PIBT without learning" in report_text
    assert "GAT-GS + CS-PIBT: lower flowtime than PIBT on" in report_text
    with pytest.raises(BenchError, match="unknown shield"):
        _spec(spec.out, shields=["coin"])


def test_a_torn_last_line_is_redone(tmp_path):
    spec = _spec(tmp_path, methods=["gat_gs"])
    run_bench(spec)
    lines = _lines(spec.file("cases"))
    spec.file("cases").write_text("\n".join(lines[:-1]) + "\n" + lines[-1][:10])
    again = run_bench(spec)
    assert again.ran == 1
    good = list(read_jsonl(spec.file("cases")))
    assert len(good) == len(lines)
    assert [s.cases for s in again.summaries] == [CASES, CASES]


def test_results_do_not_depend_on_the_worker_count(tmp_path, bench):
    spec, _ = bench
    two = _spec(tmp_path, workers=2, methods=["gat_g"])
    run_bench(two)
    one = [r for r in read_jsonl(spec.file("cases")) if r["method"] in ("gat_g", "expert")]
    assert _without_wall(read_jsonl(two.file("cases"))) == _without_wall(one)


def test_a_missing_model_names_the_file(tmp_path):
    with pytest.raises(BenchError, match=r"gat_g\.pt.*--untrained"):
        model_specs(["gat_g"], SIM, models_dir=tmp_path)


def test_the_shipped_models_are_named_by_their_package_path(tmp_path):
    """Check the outputs name a shipped model models/<file>, not this machine's venv path."""
    spec = _spec(tmp_path, untrained=False, methods=["gat_s"], cases=1)
    run_bench(spec)
    manifest = json.loads(spec.file("manifest").read_text())
    assert manifest["models"]["gat_s"]["file"] == "models/gat_s.pt"
    assert "`models/gat_s.pt`" in spec.file("report").read_text()


def test_presets_expand_categories_and_reject_unknown_names():
    assert resolve_presets(["category_1", "20x20_10"])[:2] == ["20x20_10", "28x28_20"]
    assert "50x50_100" in resolve_presets(["category_2"])
    with pytest.raises(BenchError, match="unknown preset"):
        resolve_presets(["30x30_1"])


def test_cli_runs_and_rejects_bad_input(tmp_path, capsys):
    assert main(["bench", "--presets", PRESET, "--cases", "1", "--methods", "gat_gs",
                 "--untrained", "--workers", "1", "--no-progress", "--time-limit-factor", "1",
                 "--out", str(tmp_path)]) == EXIT_OK
    assert "episodes run" in capsys.readouterr().out
    assert main(["bench", "--presets", "nope", "--out", str(tmp_path)]) == EXIT_BAD_INPUT
    assert main(["bench", "--methods", "gat_zz", "--out", str(tmp_path)]) == EXIT_BAD_INPUT
    assert "unknown method" in capsys.readouterr().err


def test_render_draws_a_bench_episode(bench, tmp_path):
    from PIL import Image

    spec, _ = bench
    record = next(r for r in read_jsonl(spec.file("cases")) if r["method"] == "gat_g")
    assert main(["render", str(spec.file("cases")), "--case", record["case"],
                 "--method", "gat_g", "--out", str(tmp_path)]) == EXIT_OK
    with Image.open(tmp_path / f"{record['case']}_gat_g.gif") as im:
        assert im.n_frames == record["steps"] + 1


def test_render_picks_the_shield_row(bench, tmp_path):
    """render --method gat_g --shield pibt draws the gat_g+pibt row, not the idle one."""
    spec, _ = bench
    record = next(r for r in read_jsonl(spec.file("cases")) if r["method"] == "gat_g+pibt")
    assert main(["render", str(spec.out), "--case", record["case"], "--method", "gat_g",
                 "--shield", "pibt", "--out", str(tmp_path), "--no-gif"]) == EXIT_OK
    assert (tmp_path / f"{record['case']}_gat_g_pibt.png").is_file()


def test_cases_the_expert_cannot_solve_are_left_out_of_every_method(tmp_path, monkeypatch):
    import gatgs_ros.evaluation.bench as bench_module

    solve = bench_module.solve_expert

    def fail_case_1(task):
        record = solve(task)
        if record["index"] == 1:
            record.update(solved=False, reason="time_limit", makespan=None, flowtime=None,
                          paths=None)
        return record

    monkeypatch.setattr(bench_module, "solve_expert", fail_case_1)
    spec = _spec(tmp_path, methods=["gat_gs", "gat_g"])
    result = run_bench(spec)
    assert result.excluded == {PRESET: [(f"{PRESET}_0001", "time_limit")]}
    assert [s.cases for s in result.summaries] == [1, 1, 1]
    assert {r["index"] for r in read_jsonl(spec.file("cases"))} == {0}
    assert f"{PRESET}_0001 (time_limit)" in spec.file("report").read_text()


def test_a_fixed_horizon_without_expert_scores_every_case(tmp_path):
    """``--horizon`` sets every limit, ``--no-expert`` drops the expert row and f_v, and the
    noswap shield adds rows beside pibt's (the baseline too), each named in the summary."""
    horizon = 40
    spec = _spec(tmp_path, methods=["gat_gs"], shields=["pibt", "noswap"], horizon=horizon,
                 solve_expert=False)
    result = run_bench(spec)
    rows = ["gat_gs+pibt", "gat_gs+noswap", "pibt", "pibt+noswap"]
    assert [s.method for s in result.summaries] == rows
    records = list(read_jsonl(spec.file("cases")))
    assert len(records) == CASES * len(rows)
    assert all(r["time_limit"] == horizon and r["steps"] <= horizon for r in records)
    assert all(r["flowtime_variation"] is None and r["expert_makespan"] is None
               for r in records)
    models = {r["method"]: r["model"] for r in records}
    assert models["pibt"].endswith(":swap:hind") and models["pibt+noswap"] == "rule:pibt:seed=0"
    # PIBT brings ten robots home within 40 steps; its SoC is set over the distance bound
    baseline = [r for r in records if r["method"].startswith("pibt")]
    assert all(r["success"] for r in baseline)
    for r in baseline:
        assert r["soc_ratio"] == pytest.approx(r["flowtime"] / r["soc_lower_bound"])
    with open(spec.file("summary")) as f:
        summary = {row["method"]: row for row in csv.DictReader(f)}
    assert "expert" not in summary
    assert summary["pibt+noswap"]["label"] == "PIBT without swap or hindrance (no learning)"
    assert summary["gat_gs+noswap"]["label"] == "GAT-GS + CS-PIBT without swap or hindrance"
    ratios = [r["soc_ratio"] for r in baseline if r["method"] == "pibt"]
    assert float(summary["pibt"]["soc_ratio_mean"]) == pytest.approx(
        sum(ratios) / len(ratios), abs=1e-3)
    report = spec.file("report").read_text()
    assert f"horizon {horizon}" in report
    with pytest.raises(BenchError, match="horizon"):
        _spec(tmp_path, horizon=0)


def test_a_lifelong_run_scores_throughput_and_resumes(tmp_path):
    """``--lifelong``: the seeded task stream for a fixed horizon, throughput per row."""
    spec = BenchSpec.from_config(tmp_path, BENCH, SIM, section="lifelong",
                                 presets=["random_20x20_8"],
                                 cases=2, horizon=30, untrained=True, workers=1,
                                 progress=False)
    assert spec.lifelong and spec.task_seed == 0 and not spec.solve_expert
    result = run_bench(spec)
    # gat_gs under CS-PIBT with and without hindrance, the pibt baseline likewise: 2 cases each
    assert result.ran == 8
    records = list(read_jsonl(spec.file("cases")))
    for r in records:
        assert r["task_seed"] == 0 and r["steps"] == 30
        assert r["goals"] == sum(len(g) for g in r["reached"])
        assert r["throughput"] == pytest.approx(r["goals"] / 30)
    with open(spec.file("lifelong")) as f:
        rows = {row["method"]: row for row in csv.DictReader(f)}
    pibt = [r["throughput"] for r in records if r["method"] == "pibt"]
    assert float(rows["pibt"]["throughput_mean"]) == pytest.approx(sum(pibt) / 2, abs=1e-3)
    assert rows["pibt"]["agents"] == "8"
    assert spec.file("throughput").stat().st_size > 0
    assert "goals reached per step" in spec.file("report").read_text()
    assert run_bench(spec).ran == 0  # resumed: nothing left to do
    other = BenchSpec.from_config(tmp_path, BENCH, SIM, section="lifelong",
                                  presets=["random_20x20_8"],
                                  cases=2, horizon=30, untrained=True, workers=1,
                                  progress=False, task_seed=1)
    assert run_bench(other).ran == 8  # another stream is another run
    with pytest.raises(BenchError, match="horizon and no expert"):
        BenchSpec.from_config(tmp_path, BENCH, SIM, section="lifelong", horizon=None,
                              solve_expert=True)
    with pytest.raises(BenchError, match="unknown bench section"):
        BenchSpec.from_config(tmp_path, BENCH, SIM, section="nope")
