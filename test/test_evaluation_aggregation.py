"""Aggregation of hand-made per-case records: success rate, Wilson CI, f_v, c_f."""

import math

import pytest

from gatgs_ros.evaluation.aggregation import (
    aggregate, communication_ratio, exclusions, paired_flowtime, summarize, wilson_interval,
    z_value,
)

CONF = 0.95


def rec(preset="20x20_10", method="gat_gs", index=0, success=True, fv=0.0, cf=10,
        makespan=20, wall=1.0):
    """A minimal cases.jsonl record."""
    return {"preset": preset, "method": method, "index": index, "success": success,
            "flowtime_variation": fv if success else None, "comm_frequency": cf,
            "makespan": makespan, "wall_time": wall}


def test_z_value_of_95_percent():
    assert z_value(0.95) == pytest.approx(1.959964, abs=1e-6)
    with pytest.raises(ValueError):
        z_value(1.0)


@pytest.mark.parametrize("k, n, low, high", [
    (5, 10, 0.2366, 0.7634),   # textbook values (Wilson 1927, Newcombe 1998)
    (0, 10, 0.0, 0.2775),
    (10, 10, 0.7225, 1.0),
    (81, 263, 0.2553, 0.3662),  # Newcombe 1998, table I
])
def test_wilson_interval_known_values(k, n, low, high):
    lo, hi = wilson_interval(k, n, CONF)
    assert lo == pytest.approx(low, abs=1e-4)
    assert hi == pytest.approx(high, abs=1e-4)


def test_wilson_interval_is_symmetric_and_inside_unit_interval():
    lo, hi = wilson_interval(3, 20, CONF)
    lo2, hi2 = wilson_interval(17, 20, CONF)
    assert lo == pytest.approx(1 - hi2) and hi == pytest.approx(1 - lo2)
    assert 0.0 <= lo < 3 / 20 < hi <= 1.0


def test_wilson_interval_of_no_cases_is_undefined():
    assert all(math.isnan(v) for v in wilson_interval(0, 0, CONF))
    with pytest.raises(ValueError):
        wilson_interval(3, 2, CONF)


def test_summary_uses_successes_only_for_fv_and_makespan():
    records = [rec(index=0, fv=0.1, cf=100, makespan=20, wall=1.0),
               rec(index=1, fv=0.2, cf=200, makespan=30, wall=2.0),
               rec(index=2, fv=0.3, cf=300, makespan=40, wall=3.0),
               rec(index=3, success=False, cf=1000, makespan=90, wall=4.0)]
    s = summarize("20x20_10", "gat_gs", records, CONF)
    assert (s.cases, s.successes) == (4, 3)
    assert s.success_rate == 0.75
    assert (s.ci_low, s.ci_high) == wilson_interval(3, 4, CONF)
    assert s.fv_n == 3
    assert s.fv_mean == pytest.approx(0.2)
    assert s.fv_std == pytest.approx(0.1)  # sample std (n - 1) of 0.1, 0.2, 0.3
    assert s.cf_mean == pytest.approx(400.0)  # failures count: (100+200+300+1000)/4
    assert s.cf_mean_success == pytest.approx(200.0)
    assert s.makespan_mean == pytest.approx(30.0)
    assert s.wall_total_s == pytest.approx(10.0) and s.wall_mean_s == pytest.approx(2.5)


def test_summary_without_successes_leaves_fv_undefined():
    s = summarize("p", "m", [rec(success=False, cf=5), rec(index=1, success=False, cf=7)],
                  CONF)
    assert s.success_rate == 0.0 and s.fv_n == 0
    assert math.isnan(s.fv_mean) and math.isnan(s.fv_std) and math.isnan(s.makespan_mean)
    assert s.cf_mean == 6.0 and math.isnan(s.cf_mean_success)
    assert s.ci_low == 0.0 and s.ci_high > 0.0


def test_one_success_has_a_mean_but_no_std():
    s = summarize("p", "m", [rec(fv=0.05), rec(index=1, success=False)], CONF)
    assert s.fv_n == 1 and s.fv_mean == 0.05 and math.isnan(s.fv_std)


def test_expert_rows_have_no_communication():
    s = summarize("p", "expert", [rec(method="expert", cf=None)], CONF)
    assert math.isnan(s.cf_mean)


def test_aggregate_groups_and_orders():
    records = [rec("b", "m2"), rec("a", "m1"), rec("b", "m1", success=False),
               rec("a", "m2", index=1)]
    rows = aggregate(records, CONF, presets=["a", "b"], methods=["m1", "m2"])
    assert [(r.preset, r.method) for r in rows] == [("a", "m1"), ("a", "m2"),
                                                    ("b", "m1"), ("b", "m2")]
    assert [(r.preset, r.method) for r in aggregate(records, CONF)] == [
        ("b", "m2"), ("b", "m1"), ("a", "m2"), ("a", "m1")]
    assert aggregate(records, CONF, presets=["a"], methods=["m1"])[0].cases == 1


def test_exclusions_list_unsolved_cases():
    experts = [{"preset": "p", "case": "p_0000", "solved": True, "reason": "solved"},
               {"preset": "p", "case": "p_0001", "solved": False, "reason": "time_limit"},
               {"preset": "q", "case": "q_0000", "solved": True, "reason": "solved"}]
    assert exclusions(experts) == {"p": [("p_0001", "time_limit")]}


def test_communication_ratio():
    rows = aggregate([rec("p", "gat_gs", cf=30), rec("p", "gat_g", cf=100),
                      rec("q", "gat_gs", cf=5)], CONF)
    assert communication_ratio(rows, "gat_gs", "gat_g") == {"p": (30.0, 100.0, 0.3)}


def test_paired_flowtime_compares_on_the_cases_both_solved():
    """Mean flowtimes over the shared successes only; a preset without the baseline is skipped."""
    def run(method, index, success, flowtime, preset="p"):
        return {"preset": preset, "method": method, "index": index, "success": success,
                "flowtime": flowtime}

    records = [run("pibt", 0, True, 100), run("pibt", 1, True, 80), run("pibt", 2, False, 999),
               run("a+pibt", 0, True, 90), run("a+pibt", 1, False, 500),
               run("a+pibt", 2, True, 50), run("a+pibt", 0, True, 10, preset="q")]
    (only,) = paired_flowtime(records, "pibt", ["a+pibt"], ["p", "q"])
    assert (only.preset, only.both, only.flowtime, only.baseline_flowtime) == ("p", 1, 90, 100)
    assert only.ratio == 0.9
