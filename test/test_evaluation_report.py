"""summary.csv, table2.md, report.md and the Fig. 7 PNGs from one hand-made aggregate."""

import csv
import math
import statistics

import pytest
from PIL import Image

from gatgs_ros.evaluation.aggregation import aggregate
from gatgs_ros.config import load_config
from gatgs_ros.evaluation.figures import write_figures
from gatgs_ros.evaluation.report import MISSING, RESULT_HEADER, write_outputs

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
                            "soc_ratio": 1.0 + 0.05 * (i + m_i) if ok else None,
                            "makespan": 20 + i + p_i, "wall_time": 0.5 + 0.1 * i})
    return out


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    config = load_config("bench")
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


def _expected(config):
    """The numbers of every (preset, method), worked out here from the records, as text."""
    dec, out = config["decimals"], {}
    z = statistics.NormalDist().inv_cdf(0.5 + float(config["confidence"]) / 2)

    def text(value, kind):
        return "" if value is None else f"{value:.{dec[kind]}f}"

    for preset in PRESETS:
        for method in METHODS:
            rs = [r for r in _records() if (r["preset"], r["method"]) == (preset, method)]
            won = [r for r in rs if r["success"]]
            n, k = len(rs), len(won)
            p = k / n
            half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
            low = (p + z * z / (2 * n) - half) / (1 + z * z / n)
            high = (p + z * z / (2 * n) + half) / (1 + z * z / n)
            fv = [r["flowtime_variation"] for r in won]
            cf = [r["comm_frequency"] for r in rs if r["comm_frequency"] is not None]
            out[(preset, method)] = {
                "label": config["labels"][method], "cases": str(n),
                "success_rate": text(p, "rate"),
                "ci": f"[{text(max(low, 0.0), 'rate')}, {text(min(high, 1.0), 'rate')}]",
                "fv_mean": text(sum(fv) / len(fv) if fv else None, "flowtime_variation"),
                "fv_std": text(statistics.stdev(fv) if len(fv) > 1 else None,
                               "flowtime_variation"),
                "fv_n": str(len(fv)),
                "cf_mean": text(sum(cf) / len(cf) if cf else None, "communication"),
                "cf": sum(cf) / len(cf) if cf else None,
                "makespan_mean": text(sum(r["makespan"] for r in won) / k if k else None,
                                      "makespan"),
                "soc_ratio_mean": text(sum(r["soc_ratio"] for r in won) / k if k else None,
                                       "ratio"),
                "wall_total_s": text(sum(r["wall_time"] for r in rs), "wall_s")}
    return out


def test_csv_holds_the_numbers_of_the_records(outputs):
    """Check summary.csv against the metrics worked out independently from the records."""
    out, _, config = outputs
    expected = _expected(config)
    for row in _csv(out, config):
        want = expected[(row["preset"], row["method"])]
        assert f"[{row['ci_low']}, {row['ci_high']}]" == want["ci"]
        same = [k for k in want if k not in ("ci", "cf")]
        assert {k: row[k] for k in same} == {k: want[k] for k in same}
    # the hand-made records cover both signs of every branch
    assert expected[("20x20_10", "gat_g")]["fv_std"] == ""  # one successful case
    assert expected[("28x28_20", "expert")]["cf_mean"] == ""


def test_report_tables_hold_the_numbers_of_the_records(outputs):
    """Check each results row of report.md, cell by cell in header order, against the records."""
    out, _, config = outputs
    report = (out / config["files"]["report"]).read_text()
    rows = _md_rows(report)
    assert list(RESULT_HEADER) in rows
    for (preset, method), want in _expected(config).items():
        cells = [preset, want["label"], want["cases"], want["success_rate"], want["ci"],
                 want["fv_mean"], want["fv_std"], want["fv_n"], want["cf_mean"],
                 want["makespan_mean"], want["soc_ratio_mean"], want["wall_total_s"], ""]
        assert [c or MISSING for c in cells] in rows, f"{preset} {method} not in the report"


def test_table2_ratio_matches_the_records(outputs):
    """Check Table 2 (table2.md and the report's copy) against the records' c_f means."""
    out, _, config = outputs
    expected = _expected(config)
    table = _md_rows((out / config["files"]["table2"]).read_text())[1:]
    assert [r[0] for r in table] == ["50x50_20", "50x50_60"]  # category 2 only
    dec = config["decimals"]
    for preset, agents, ours, base, ratio, p_ours, p_base, p_ratio in table:
        want_ours, want_base = expected[(preset, "gat_gs")], expected[(preset, "gat_g")]
        assert agents == preset.rsplit("_", 1)[1]
        assert (ours, base) == (want_ours["cf_mean"], want_base["cf_mean"])
        assert ratio == f"{want_ours['cf'] / want_base['cf']:.{dec['ratio']}f}"
        paper = config["paper"]["table2"][preset]
        assert float(p_ours) == paper["gat_gs"] and float(p_base) == paper["gat_g"]
        assert p_ratio == f"{paper['gat_gs'] / paper['gat_g']:.{dec['ratio']}f}"
    report = (out / config["files"]["report"]).read_text()
    assert all(r in _md_rows(report) for r in table)


def test_report_sets_the_paper_beside_ours(outputs):
    out, _, config = outputs
    report = (out / config["files"]["report"]).read_text()
    rows = _expected(config)
    claims = {r[0]: r for r in _md_rows(report)}
    top = claims["GAT-GS success, 50x50_60"]
    assert top[1] == "> 0.930" and top[2] == rows[("50x50_60", "gat_gs")]["success_rate"]
    cat1 = claims["GAT-GS success, category 1 (min - max)"]
    rates = sorted(rows[(p, "gat_gs")]["success_rate"] for p in PRESETS[:2])
    assert cat1[2] == f"{rates[0]} - {rates[-1]}"
    assert "50x50_60_0004 (time_limit)" in report
    assert "untrained" in report
