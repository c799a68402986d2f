"""Paired comparison of two methods on the same cases: McNemar, Newcombe, the t interval."""

import json
import math

import pytest

from gatgs_ros.cli.main import main
from gatgs_ros.evaluation.aggregation import wilson_interval
from gatgs_ros.evaluation.paired import (
    HOLDS, NOT_SHOWN, REVERSED, compare_all, compare_paired, mcnemar_exact, mean_interval,
    newcombe_paired_interval, t_value,
)

CONF = 0.95


@pytest.mark.parametrize("b, c, p", [
    (12, 2, 2 * (1 + 14 + 91) / 2 ** 14),   # 2 P(X <= 2), X ~ Bin(14, 1/2)
    (5, 0, 2 / 2 ** 5),
    (0, 5, 2 / 2 ** 5),
    (3, 3, 1.0),                             # 2 P(X <= 3) > 1 for Bin(6, 1/2): capped
    (0, 0, 1.0),                             # nothing discordant
    (1, 6, 2 * (1 + 7) / 2 ** 7),
    (10, 20, 2 * sum(math.comb(30, i) for i in range(11)) / 2 ** 30),
])
def test_mcnemar_exact_by_hand(b, c, p):
    assert mcnemar_exact(b, c) == pytest.approx(p, rel=1e-12)


def test_mcnemar_against_a_binomial_sum_written_differently():
    """P(|X - n/2| >= |b - n/2|), summed over both tails without the doubling."""
    for b, c in [(7, 2), (40, 60), (13, 13), (0, 1), (9, 8)]:
        n = b + c
        far = abs(b - n / 2)
        both_tails = sum(math.comb(n, i) for i in range(n + 1) if abs(i - n / 2) >= far)
        assert mcnemar_exact(b, c) == pytest.approx(min(1.0, both_tails / 2 ** n), rel=1e-12)
    with pytest.raises(ValueError):
        mcnemar_exact(-1, 2)


def test_newcombe_published_example():
    """Newcombe (1998), the paired table (36, 12, 2, 0): method 10 gives 0.0569 to 0.3404."""
    low, high = newcombe_paired_interval(36, 12, 2, 0, CONF)
    assert low == pytest.approx(0.0569, abs=5e-5) and high == pytest.approx(0.3404, abs=5e-5)
    # another implementation of method 10 gives these to more digits
    assert low == pytest.approx(0.056929584, abs=1e-8)
    assert high == pytest.approx(0.340427603, abs=1e-8)


def test_newcombe_by_hand():
    """The formula worked step by step for (a, b, c, d) = (30, 9, 3, 8), n = 50."""
    a, b, c, d, n = 30, 9, 3, 8, 50
    z = 1.959963984540054

    def wilson(k):
        p = k / n
        centre = (2 * n * p + z * z) / (2 * (n + z * z))
        half = z * math.sqrt(z * z + 4 * n * p * (1 - p)) / (2 * (n + z * z))
        return centre - half, centre + half
    p1, p2 = 39 / 50, 33 / 50
    l1, u1 = wilson(39)
    l2, u2 = wilson(33)
    phi = (30 * 8 - 9 * 3 - 25) / math.sqrt(39 * 11 * 33 * 17)   # ad - bc = 213 > n/2
    delta = math.sqrt((p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2)
    eps = math.sqrt((u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2)
    low, high = newcombe_paired_interval(a, b, c, d, CONF)
    assert low == pytest.approx(0.12 - delta, abs=1e-9)
    assert high == pytest.approx(0.12 + eps, abs=1e-9)
    assert low < 0.12 < high


def test_newcombe_phi_correction_and_empty_margins():
    """0 <= ad - bc <= n/2 makes phi 0 (the unpaired square-and-add); an empty margin too."""
    a, b, c, d = 5, 5, 5, 6   # ad - bc = 5 <= n/2 = 10.5
    low, high = newcombe_paired_interval(a, b, c, d, CONF)
    n = 21
    l1, u1 = wilson_interval(10, n, CONF)
    assert low == pytest.approx(-math.sqrt((10 / n - l1) ** 2 + (u1 - 10 / n) ** 2))
    assert high == pytest.approx(-low)
    # every case failed by both: phi = 0, the interval is +- the Wilson half-widths at 0
    low, high = newcombe_paired_interval(0, 0, 0, 20, CONF)
    _, u = wilson_interval(0, 20, CONF)
    assert (low, high) == (pytest.approx(-u), pytest.approx(u))
    assert all(math.isnan(v) for v in newcombe_paired_interval(0, 0, 0, 0, CONF))


def test_newcombe_mirrors_and_stays_inside():
    one = newcombe_paired_interval(10, 3, 1, 65, CONF)
    other = newcombe_paired_interval(10, 1, 3, 65, CONF)
    assert other[0] == pytest.approx(-one[1]) and other[1] == pytest.approx(-one[0])
    low, high = newcombe_paired_interval(0, 3, 0, 0, CONF)
    assert -1.0 <= low < 1.0 and high == pytest.approx(1.0)


@pytest.mark.parametrize("df, t95, t90, t99", [  # printed t tables, two-sided
    (1, 12.706, 6.314, 63.657), (2, 4.303, 2.920, 9.925), (3, 3.182, 2.353, 5.841),
    (5, 2.571, 2.015, 4.032), (10, 2.228, 1.812, 3.169), (29, 2.045, 1.699, 2.756),
    (60, 2.000, 1.671, 2.660), (120, 1.980, 1.658, 2.617),
])
def test_t_value_against_the_table(df, t95, t90, t99):
    assert t_value(0.95, df) == pytest.approx(t95, abs=6e-4)
    assert t_value(0.90, df) == pytest.approx(t90, abs=6e-4)
    assert t_value(0.99, df) == pytest.approx(t99, abs=6e-4)
    with pytest.raises(ValueError):
        t_value(0.95, 0)


def test_mean_interval_by_hand():
    values = [0.1, -0.2, 0.05, 0.0, 0.3]
    mean, low, high = mean_interval(values, CONF)
    assert mean == pytest.approx(0.05)
    # sample sd of the five values, times t(0.975, 4) = 2.776445 / sqrt(5)
    sd = math.sqrt(sum((v - 0.05) ** 2 for v in values) / 4)
    assert high - mean == pytest.approx(2.776445 * sd / math.sqrt(5), rel=1e-5)
    assert mean - low == pytest.approx(high - mean)
    one = mean_interval([0.2], CONF)
    assert one[0] == 0.2 and math.isnan(one[1]) and math.isnan(one[2])
    assert all(math.isnan(v) for v in mean_interval([], CONF))


def rec(case, success, fv=None):
    """A minimal eval record."""
    return {"case": case, "success": success, "flowtime_variation": fv if success else None}


def test_compare_paired_on_synthetic_records():
    """Table (a, b, c, d) = (3, 4, 1, 2) over 10 cases, f_v differences on the 3 both solve."""
    ref = [rec(0, True, 0.10), rec(1, True, 0.00), rec(2, True, 0.05),
           rec(3, True, 0.2), rec(4, True, 0.1), rec(5, True, 0.0), rec(6, True, 0.3),
           rec(7, False), rec(8, False), rec(9, False), rec(99, True, 0.0)]  # 99 unpaired
    other = [rec(0, True, 0.20), rec(1, True, 0.10), rec(2, True, 0.05),
             rec(3, False), rec(4, False), rec(5, False), rec(6, False),
             rec(7, True, 0.4), rec(8, False), rec(9, False)]
    cmp = compare_paired("gat_gs", ref, "gat_s", other, CONF)
    assert (cmp.both, cmp.only_reference, cmp.only_method, cmp.neither) == (3, 4, 1, 2)
    assert cmp.cases == 10 and cmp.unpaired == 1
    assert cmp.reference_success == 0.7 and cmp.method_success == 0.4
    assert cmp.difference == pytest.approx(0.3)
    assert (cmp.ci_low, cmp.ci_high) == newcombe_paired_interval(3, 4, 1, 2, CONF)
    assert cmp.reference_ci == wilson_interval(7, 10, CONF)
    assert cmp.mcnemar_p == pytest.approx(2 * (1 + 5) / 2 ** 5)
    assert cmp.verdict == NOT_SHOWN  # 10 cases are too few
    assert cmp.fv_n == 3
    assert cmp.fv_reference == pytest.approx(0.05) and cmp.fv_method == pytest.approx(0.35 / 3)
    diffs = [-0.1, -0.1, 0.0]
    assert cmp.fv_difference == pytest.approx(sum(diffs) / 3)
    assert (cmp.fv_ci_low, cmp.fv_ci_high) == pytest.approx(mean_interval(diffs, CONF)[1:])
    text = cmp.line({"gat_gs": "GAT-GS", "gat_s": "GAT-S"})
    assert text.startswith("GAT-GS vs GAT-S: success 0.700 vs 0.400 on 10 cases, "
                           "difference +0.300 [95% CI ")
    assert "McNemar p=0.375 (4 vs 1 discordant): not shown" in text
    assert json.loads(json.dumps(cmp.as_dict()))["reference_ci"] == list(cmp.reference_ci)


def test_verdicts_hold_reverse_and_duplicates():
    ref = [rec(i, i < 150, 0.01) for i in range(200)]
    other = [rec(i, i < 100, 0.05) for i in range(200)]
    cmp = compare_paired("a", ref, "b", other, CONF)
    assert cmp.verdict == HOLDS and cmp.mcnemar_p < 1e-10
    assert cmp.fv_n == 100 and cmp.fv_difference == pytest.approx(-0.04)
    # constant differences: a zero-width interval below 0, so the lower f_v holds
    assert cmp.fv_verdict == HOLDS
    back = compare_paired("b", other, "a", ref, CONF)
    assert back.verdict == REVERSED and back.fv_verdict == REVERSED
    assert back.ci_low == pytest.approx(-cmp.ci_high)
    rows = compare_all({"a": ref, "b": other, "c": ref}, "a", CONF)
    assert [(r.reference, r.method) for r in rows] == [("a", "b"), ("a", "c")]
    assert rows[1].difference == 0 and rows[1].mcnemar_p == 1.0
    with pytest.raises(ValueError, match="two records"):
        compare_paired("a", ref + ref[:1], "b", other, CONF)
    with pytest.raises(ValueError, match="reference"):
        compare_all({"b": other}, "a", CONF)


def test_eval_cli_paired_against(tmp_path, capsys):
    """Check ``gatgs eval --paired-against`` prints a line per other variant and writes JSON."""
    cases = tmp_path / "cases"
    assert main(["cases", "--preset", "20x20_10", "--count", "3", "--seed", "5",
                 "--out", str(cases)]) == 0
    out, summary = tmp_path / "res.jsonl", tmp_path / "s" / "summary.json"
    assert main(["eval", "--cases", str(cases), "--variants", "gat_gs,gat_g,pibt",
                 "--untrained", "--seed", "1", "--gain", "8", "--out", str(out),
                 "--paired-against", "gat_gs", "--summary-out", str(summary),
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "GAT-GS vs GAT-G: success" in printed and "GAT-GS vs PIBT (no learning)" in printed
    doc = json.loads(summary.read_text())
    assert doc["paired_against"] == "gat_gs" and doc["cases"] == 3
    assert [v["variant"] for v in doc["variants"]] == ["gat_gs", "gat_g", "pibt"]
    assert [p["method"] for p in doc["paired"]] == ["gat_g", "pibt"]
    # the comparison is the one of the written records, recomputed here
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    by = {v: [r for r in lines if r["variant"] == v] for v in ("gat_gs", "gat_g")}
    again = compare_paired("gat_gs", by["gat_gs"], "gat_g", by["gat_g"], 0.95)
    assert doc["paired"][0]["both"] == again.both
    assert doc["paired"][0]["only_reference"] == again.only_reference
    assert doc["paired"][0]["only_method"] == again.only_method
    assert main(["eval", "--cases", str(cases), "--variants", "gat_gs,gat_g", "--untrained",
                 "--paired-against", "gat_s", "--no-progress"]) == 2
    assert main(["eval", "--cases", str(cases), "--variants", "gat_gs", "--untrained",
                 "--paired-against", "gat_gs", "--no-progress"]) == 2
