"""summary.csv, table2.md, report.md and the Fig. 7 PNGs from one hand-made aggregate."""

import csv

import pytest
from PIL import Image

from gatgs_ros.evaluation.aggregation import aggregate
from gatgs_ros.evaluation.bench import bench_config
from gatgs_ros.evaluation.figures import write_figures
from gatgs_ros.evaluation.report import MISSING, result_cells, write_outputs

METHODS = ["expert", "gat_gs", "gat_g"]
PRESETS = ["20x20_10", "28x28_20", "50x50_20", "50x50_60"]


def _records():
    out = []
    for p_i, preset in enumerate(PRESETS):
        for m_i, method in enumerate(METHODS):
            for i in range(4):
                ok = method == "expert" or i < 3 - m_i + (p_i % 2)
                out.append({"preset": preset, "method": method, "index": i, "success": ok,
                            "flowtime_variation": (0.0 if method == "expert"
                                                   else 0.01 * (i + m_i + p_i)) if ok else None,
                            "comm_frequency": None if method == "expert"
                            else 100.0 * (m_i * 3 + 1) * (p_i + 1) + i,
                            "makespan": 20 + i + p_i, "wall_time": 0.5 + 0.1 * i})
    return out


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    config = bench_config()
    out = tmp_path_factory.mktemp("report")
    summaries = aggregate(_records(), config["confidence"], PRESETS, METHODS)
    manifest = {"presets": PRESETS, "methods": METHODS[1:], "expert": "expert",
                "expert_model": "ecbs:w=1.1", "cases": 4, "seed": 0, "time_limit_factor": 3.0,
                "untrained": True, "models": {}, "expert_cases": 17, "expert_solved": 16,
                "runs": [{"wall_s": 1.0, "workers": 1, "episodes_run": 32}]}
    excluded = {"50x50_60": [("50x50_60_0004", "time_limit")]}
    files = write_outputs(out, summaries, excluded, manifest, config)
    files += write_figures(out, summaries, config)
    return out, files, config


def _csv(out, config):
    with (out / config["files"]["summary"]).open() as fh:
        return list(csv.DictReader(fh))


def _md_rows(text):
    return [[c.strip() for c in line.strip().strip("|").split("|")]
            for line in text.splitlines() if line.startswith("| ")]


def test_every_file_is_written(outputs):
    out, files, config = outputs
    names = {config["files"][k] for k in ("summary", "table2", "report", "fig7")}
    names |= set(config["files"]["fig7_panels"].values())
    assert names == {f.name for f in files}
    for f in files:
        assert f.stat().st_size > 0
        if f.suffix == ".png":
            with Image.open(f) as im:
                im.verify()


def test_csv_has_one_row_per_method_and_preset(outputs):
    out, _, config = outputs
    rows = _csv(out, config)
    expected = [(p, m) for p in PRESETS for m in METHODS]
    assert [(r["preset"], r["method"]) for r in rows] == expected
    assert rows[0]["label"] == config["labels"]["expert"]
    assert all(r["cf_mean"] == "" for r in rows if r["method"] == "expert")


def test_report_numbers_equal_the_csv(outputs):
    out, _, config = outputs
    report = (out / config["files"]["report"]).read_text()
    table_rows = _md_rows(report)
    for row in _csv(out, config):
        cells = [c if c else MISSING for c in result_cells(row)]
        assert cells in table_rows, f"{row['preset']} {row['method']} not in the report"
        assert row["success_rate"] in cells and row["fv_mean"] in cells + [""]


def test_table2_ratio_matches_the_csv(outputs):
    out, _, config = outputs
    rows = {(r["preset"], r["method"]): r for r in _csv(out, config)}
    table = _md_rows((out / config["files"]["table2"]).read_text())[1:]
    assert [r[0] for r in table] == ["50x50_20", "50x50_60"]  # category 2 only
    for preset, agents, ours, base, ratio, p_ours, p_base, p_ratio in table:
        assert ours == rows[(preset, "gat_gs")]["cf_mean"]
        assert base == rows[(preset, "gat_g")]["cf_mean"]
        assert float(ratio) == pytest.approx(float(ours) / float(base), abs=1e-3)
        paper = config["paper"]["table2"][preset]
        assert float(p_ours) == paper["gat_gs"] and float(p_base) == paper["gat_g"]
    report = (out / config["files"]["report"]).read_text()
    assert all(r in _md_rows(report) for r in table)


def test_report_sets_the_paper_beside_ours(outputs):
    out, _, config = outputs
    report = (out / config["files"]["report"]).read_text()
    rows = {(r["preset"], r["method"]): r for r in _csv(out, config)}
    claims = {r[0]: r for r in _md_rows(report)}
    top = claims["GAT-GS success, 50x50_60"]
    assert top[1] == "> 0.930" and top[2] == rows[("50x50_60", "gat_gs")]["success_rate"]
    cat1 = claims["GAT-GS success, category 1 (min - max)"]
    rates = sorted(rows[(p, "gat_gs")]["success_rate"] for p in PRESETS[:2])
    assert cat1[2] == f"{rates[0]} - {rates[-1]}"
    assert "50x50_60_0004 (time_limit)" in report
    assert "untrained" in report
