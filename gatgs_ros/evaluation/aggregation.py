"""Per-case records to the metrics of section 5.2: pure functions, one place for the conventions.

A record is one ``(preset, method, case)`` line of ``cases.jsonl`` (see
:mod:`gatgs_ros.evaluation.bench`); only the keys named here are read.  For each
``(preset, method)``:

* **success rate** ``s_r = successes / cases`` over the cases the expert solved
  (unsolved cases never reach this module), with a two-sided **Wilson score
  interval** at the configured confidence (0.95): it stays inside [0, 1] and is
  sensible at 0 % and 100 %, where the normal approximation collapses.
* **flowtime variation** ``f_v = (E - E*) / E*`` over the **successful cases
  only** (a failed case has no completion time); mean, sample standard
  deviation (``n - 1``; none below two values) and their count ``fv_n``.
* **communication frequency** ``c_f``: features received per case, summed over
  steps and agents; the mean over **all** cases (a failed case communicates
  until the time limit, which is what the robots spend), and over the
  successful ones separately.
* **makespan**, and the **sum of costs over its lower bound** (the flowtime
  over the sum of start-goal distances: no expert needed): means over the
  successful cases; **wall time**: total and mean
  per case of the rollout (the expert row: of the solve), and the total CPU
  time, which a busy machine does not inflate.

Lifelong episodes (:func:`summarize_lifelong`) are scored by **throughput**, goals
reached per step over the horizon: its mean over the cases with a normal interval
(``z`` times the standard error), goals and transfers per case.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import asdict, dataclass
from typing import Dict, Iterable, List, Optional, Sequence, Tuple


def z_value(confidence: float) -> float:
    """Return the normal quantile of a two-sided ``confidence`` interval (0.95 -> 1.96)."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    return statistics.NormalDist().inv_cdf(0.5 + confidence / 2.0)


def wilson_interval(successes: int, n: int, confidence: float) -> Tuple[float, float]:
    """Wilson score interval of a proportion ``successes / n``; ``(nan, nan)`` when ``n == 0``."""
    if n < 0 or not 0 <= successes <= max(n, 0):
        raise ValueError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return math.nan, math.nan
    z = z_value(confidence)
    p = successes / n
    z2n = z * z / n
    centre = (p + z2n / 2.0) / (1.0 + z2n)
    half = z / (1.0 + z2n) * math.sqrt(p * (1.0 - p) / n + z2n / (4.0 * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def _mean(values: Sequence[float]) -> float:
    return statistics.fmean(values) if values else math.nan


def _std(values: Sequence[float]) -> float:
    return statistics.stdev(values) if len(values) >= 2 else math.nan


@dataclass(frozen=True)
class Summary:
    """The aggregate metrics of one method on one preset (one row of ``summary.csv``)."""

    preset: str
    method: str
    cases: int
    successes: int
    success_rate: float
    ci_low: float
    ci_high: float
    fv_n: int
    fv_mean: float
    fv_std: float
    cf_mean: float
    cf_mean_success: float
    makespan_mean: float
    soc_ratio_mean: float
    wall_total_s: float
    wall_mean_s: float
    cpu_total_s: float

    def as_dict(self) -> dict:
        """Return the fields as a plain dict, in column order."""
        return asdict(self)


COLUMNS = tuple(Summary.__dataclass_fields__)


def summarize(preset: str, method: str, records: Sequence[dict],
              confidence: float) -> Summary:
    """Aggregate the records of one ``(preset, method)`` (see the module doc)."""
    n = len(records)
    won = [r for r in records if r["success"]]
    low, high = wilson_interval(len(won), n, confidence)
    fv = [float(r["flowtime_variation"]) for r in won
          if r.get("flowtime_variation") is not None]
    cf = [float(r["comm_frequency"]) for r in records if r.get("comm_frequency") is not None]
    cf_won = [float(r["comm_frequency"]) for r in won if r.get("comm_frequency") is not None]
    wall = [float(r["wall_time"]) for r in records]
    cpu = [float(r["cpu_time"]) for r in records if r.get("cpu_time") is not None]
    return Summary(
        preset=preset, method=method, cases=n, successes=len(won),
        success_rate=len(won) / n if n else math.nan, ci_low=low, ci_high=high,
        fv_n=len(fv), fv_mean=_mean(fv), fv_std=_std(fv),
        cf_mean=_mean(cf), cf_mean_success=_mean(cf_won),
        makespan_mean=_mean([float(r["makespan"]) for r in won]),
        soc_ratio_mean=_mean([float(r["soc_ratio"]) for r in won
                              if r.get("soc_ratio") is not None]),
        wall_total_s=math.fsum(wall), wall_mean_s=_mean(wall),
        cpu_total_s=math.fsum(cpu) if cpu else math.nan)


def aggregate(records: Iterable[dict], confidence: float,
              presets: Optional[Sequence[str]] = None,
              methods: Optional[Sequence[str]] = None) -> List[Summary]:
    """One :class:`Summary` per ``(preset, method)`` present, in ``presets`` x ``methods`` order.

    Without an order, presets and methods come in order of first appearance.
    """
    groups: Dict[Tuple[str, str], List[dict]] = {}
    for record in records:
        groups.setdefault((record["preset"], record["method"]), []).append(record)
    if presets is None:
        presets = list(dict.fromkeys(p for p, _ in groups))
    if methods is None:
        methods = list(dict.fromkeys(m for _, m in groups))
    return [summarize(p, m, groups[(p, m)], confidence)
            for p in presets for m in methods if (p, m) in groups]


@dataclass(frozen=True)
class LifelongSummary:
    """Throughput of one method over lifelong episodes: mean goals a step, its interval."""

    method: str
    cases: int
    throughput_mean: float
    ci_low: float
    ci_high: float
    goals_mean: float
    cf_mean: float
    wall_mean_s: float

    def as_dict(self) -> dict:
        """Return the fields as a plain dict."""
        return asdict(self)


def summarize_lifelong(method: str, records: Sequence[dict],
                       confidence: float) -> LifelongSummary:
    """Mean throughput over the cases, with a normal interval (mean +- z s / sqrt(n))."""
    values = [float(r["throughput"]) for r in records]
    mean, half = _mean(values), math.nan
    if len(values) >= 2:
        half = z_value(confidence) * _std(values) / math.sqrt(len(values))
    return LifelongSummary(
        method=method, cases=len(values), throughput_mean=mean, ci_low=mean - half,
        ci_high=mean + half,
        goals_mean=_mean([float(sum(len(g) for g in r["reached"])) for r in records]),
        cf_mean=_mean([float(r["comm_frequency"]) for r in records]),
        wall_mean_s=_mean([float(r["wall_time"]) for r in records]))


def exclusions(expert_records: Iterable[dict]) -> Dict[str, List[Tuple[str, str]]]:
    """Per preset, the ``(case, reason)`` of every case the expert did not solve."""
    out: Dict[str, List[Tuple[str, str]]] = {}
    for record in expert_records:
        if not record["solved"]:
            out.setdefault(record["preset"], []).append((record["case"], record["reason"]))
    return out


@dataclass(frozen=True)
class PairedFlowtime:
    """A method against a baseline on the cases both solved, on one preset."""

    preset: str
    method: str
    both: int
    flowtime: float
    baseline_flowtime: float

    @property
    def ratio(self) -> float:
        """Mean flowtime of the method over the baseline's (< 1: the method is faster)."""
        return self.flowtime / self.baseline_flowtime if self.baseline_flowtime else math.nan


def paired_flowtime(records: Iterable[dict], baseline: str, methods: Sequence[str],
                    presets: Sequence[str]) -> List[PairedFlowtime]:
    """Per preset and method: mean flowtimes over the cases both it and ``baseline`` solved.

    Comparing on the shared successes keeps a method that fails the hard cases
    from looking fast.
    """
    won: Dict[Tuple[str, str], Dict[int, int]] = {}
    for r in records:
        if r["success"]:
            won.setdefault((r["preset"], r["method"]), {})[r["index"]] = r["flowtime"]
    out = []
    for preset in presets:
        base = won.get((preset, baseline), {})
        for method in methods:
            mine = won.get((preset, method))
            if mine is None or not base:
                continue
            both = sorted(set(mine) & set(base))
            out.append(PairedFlowtime(preset, method, len(both),
                                      _mean([mine[i] for i in both]),
                                      _mean([base[i] for i in both])))
    return out


def communication_ratio(summaries: Iterable[Summary], method: str, baseline: str
                        ) -> Dict[str, Tuple[float, float, float]]:
    """Per preset with both methods: ``(c_f method, c_f baseline, method / baseline)``."""
    cf = {(s.preset, s.method): s.cf_mean for s in summaries}
    out = {}
    for (preset, m), value in cf.items():
        if m != method or (preset, baseline) not in cf:
            continue
        base = cf[(preset, baseline)]
        out[preset] = (value, base, value / base if base else math.nan)
    return out
