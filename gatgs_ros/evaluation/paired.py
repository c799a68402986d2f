"""Two methods on the same cases: paired success and flowtime-variation comparisons.

The ablation of section 5.4 runs GAT-GS and each ablated variant on the same
cases, so their outcomes are paired and a case both solve (or both fail) says
nothing about which is better.  For a ``reference`` method against another
``method`` over the cases both were run on (matched by a record key, ``case``
by default):

* the 2 x 2 table of outcomes: ``both`` solved, ``only_reference``,
  ``only_method``, ``neither``;
* the **success difference** ``reference - method`` with **Newcombe's paired
  interval** (method 10 of Newcombe 1998, Stat. Med. 17:2635-2650; the worked
  example of Altman et al., *Statistics with Confidence*, 2000, p. 52): the two
  Wilson score intervals of the success rates combined through the phi
  coefficient of the table, whose numerator ``ad - bc`` becomes
  ``max(ad - bc - n/2, 0)`` when positive (0 when a margin is empty);
* the **exact McNemar test**: two-sided binomial test of the discordant cases,
  ``p = min(1, 2 P(X <= min(b, c)))`` for ``X ~ Bin(b + c, 1/2)`` (``1`` with no
  discordant case), in exact integer arithmetic;
* the **flowtime variation** on the cases **both** solved: the mean of the
  per-case differences ``f_v(reference) - f_v(method)`` (negative: the reference
  is closer to the expert) with a Student ``t`` interval (``n - 1`` degrees of
  freedom; none below two cases).

A ``verdict`` reads the success interval for the claim "the reference solves
more cases": ``holds`` when it lies above 0, ``reversed`` when below, else
``not shown``; ``fv_verdict`` does the same for "the reference has the lower
``f_v``".  Pure functions, no torch.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import asdict, dataclass
from fractions import Fraction
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

from gatgs_ros.evaluation.aggregation import wilson_interval, z_value

HOLDS, REVERSED, NOT_SHOWN = "holds", "reversed", "not shown"


def mcnemar_exact(only_first: int, only_second: int) -> float:
    """Return the two-sided exact McNemar p-value of the discordant counts ``b`` and ``c``."""
    if only_first < 0 or only_second < 0:
        raise ValueError(f"discordant counts must be >= 0, got {only_first}, {only_second}")
    n = only_first + only_second
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(only_first, only_second) + 1))
    return float(min(Fraction(1), Fraction(2 * tail, 2 ** n)))


def newcombe_paired_interval(a: int, b: int, c: int, d: int,
                             confidence: float) -> Tuple[float, float]:
    """Newcombe's interval (method 10) for ``(a + b)/n - (a + c)/n`` of a paired 2 x 2 table.

    ``a``: both succeed, ``b``: only the first, ``c``: only the second,
    ``d``: neither; ``(nan, nan)`` for an empty table.
    """
    if min(a, b, c, d) < 0:
        raise ValueError(f"counts must be >= 0, got {(a, b, c, d)}")
    n = a + b + c + d
    if n == 0:
        return math.nan, math.nan
    p1, p2 = (a + b) / n, (a + c) / n
    l1, u1 = wilson_interval(a + b, n, confidence)
    l2, u2 = wilson_interval(a + c, n, confidence)
    margins = (a + b) * (c + d) * (a + c) * (b + d)
    cross = a * d - b * c
    if margins == 0:
        phi = 0.0
    else:
        phi = (max(cross - n / 2.0, 0.0) if cross > 0 else cross) / math.sqrt(margins)
    theta = p1 - p2
    lower = theta - math.sqrt(max(0.0, (p1 - l1) ** 2 - 2.0 * phi * (p1 - l1) * (u2 - p2)
                                  + (u2 - p2) ** 2))
    upper = theta + math.sqrt(max(0.0, (u1 - p1) ** 2 - 2.0 * phi * (u1 - p1) * (p2 - l2)
                                  + (p2 - l2) ** 2))
    return max(-1.0, lower), min(1.0, upper)


def _t_two_sided_mass(t: float, df: int) -> float:
    """Return ``P(|T| <= t)`` of Student's ``T``, integer ``df`` (Abramowitz-Stegun 26.7.3-4)."""
    theta = math.atan(t / math.sqrt(df))
    s, c2 = math.sin(theta), math.cos(theta) ** 2
    if df % 2 == 0:
        term = total = 1.0
        for k in range(2, df, 2):
            term *= c2 * (k - 1) / k
            total += term
        return s * total
    if df == 1:
        return 2.0 * theta / math.pi
    term = total = math.cos(theta)
    for k in range(2, df - 1, 2):
        term *= c2 * k / (k + 1)
        total += term
    return 2.0 / math.pi * (theta + s * total)


def t_value(confidence: float, df: int) -> float:
    """Return Student's ``t`` quantile of a two-sided ``confidence`` interval (df integer >= 1)."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    low, high = 0.0, max(1.0, z_value(confidence))
    while _t_two_sided_mass(high, df) < confidence:
        low, high = high, 2.0 * high
    for _ in range(200):
        mid = (low + high) / 2.0
        if _t_two_sided_mass(mid, df) < confidence:
            low = mid
        else:
            high = mid
        if high - low <= 1e-12 * high:
            break
    return (low + high) / 2.0


def mean_interval(values: Sequence[float], confidence: float) -> Tuple[float, float, float]:
    """Return ``(mean, low, high)``: a Student ``t`` interval (nan bounds below two values)."""
    if not values:
        return math.nan, math.nan, math.nan
    mean = statistics.fmean(values)
    if len(values) < 2:
        return mean, math.nan, math.nan
    half = t_value(confidence, len(values) - 1) * statistics.stdev(values) / math.sqrt(
        len(values))
    return mean, mean - half, mean + half


def verdict(low: float, high: float) -> str:
    """Read an interval of ``reference - method`` (or its negative): holds, reversed, not shown."""
    if low > 0.0:
        return HOLDS
    if high < 0.0:
        return REVERSED
    return NOT_SHOWN


@dataclass(frozen=True)
class PairedComparison:
    """A reference method against another on the cases both were run on (see the module doc)."""

    reference: str
    method: str
    confidence: float
    cases: int
    both: int
    only_reference: int
    only_method: int
    neither: int
    reference_success: float
    method_success: float
    reference_ci: Tuple[float, float]
    method_ci: Tuple[float, float]
    difference: float
    ci_low: float
    ci_high: float
    mcnemar_p: float
    verdict: str
    fv_n: int
    fv_reference: float
    fv_method: float
    fv_difference: float
    fv_ci_low: float
    fv_ci_high: float
    fv_verdict: str
    unpaired: int

    def as_dict(self) -> dict:
        """Return the fields as a plain JSON-able dict (intervals as lists)."""
        out = asdict(self)
        out["reference_ci"] = list(self.reference_ci)
        out["method_ci"] = list(self.method_ci)
        return out

    def line(self, labels: Optional[Dict[str, str]] = None) -> str:
        """Return the one-line report: success, difference [CI], McNemar p, f_v, verdict."""
        labels = labels or {}
        ref, other = (labels.get(m, m) for m in (self.reference, self.method))
        pct = round(100 * self.confidence)
        fv = (f"f_v {self.fv_reference:.4f} vs {self.fv_method:.4f} on the {self.fv_n} cases "
              f"both solve, difference {self.fv_difference:+.4f} "
              f"[{pct}% CI {self.fv_ci_low:+.4f}, {self.fv_ci_high:+.4f}]"
              if self.fv_n else "f_v: no case both solve")
        return (f"{ref} vs {other}: success {self.reference_success:.3f} vs "
                f"{self.method_success:.3f} on {self.cases} cases, difference "
                f"{self.difference:+.3f} [{pct}% CI {self.ci_low:+.3f}, {self.ci_high:+.3f}], "
                f"McNemar p={self.mcnemar_p:.3g} ({self.only_reference} vs "
                f"{self.only_method} discordant): {self.verdict}; {fv}")


def _by_key(records: Iterable[dict], key: str, name: str) -> Dict[object, dict]:
    out: Dict[object, dict] = {}
    for record in records:
        k = record[key]
        if k in out:
            raise ValueError(f"{name}: two records for {key} {k!r}")
        out[k] = record
    return out


def compare_paired(reference: str, reference_records: Iterable[dict], method: str,
                   method_records: Iterable[dict], confidence: float,
                   key: str = "case") -> PairedComparison:
    """Compare ``method`` with ``reference`` on the cases (``record[key]``) both were run on.

    Records need ``success`` and, on success, ``flowtime_variation``; a case
    only one of them was run on is counted in ``unpaired`` and left out.
    """
    ref = _by_key(reference_records, key, reference)
    mine = _by_key(method_records, key, method)
    shared = [k for k in ref if k in mine]
    unpaired = len(ref) + len(mine) - 2 * len(shared)
    table = {(True, True): 0, (True, False): 0, (False, True): 0, (False, False): 0}
    fv_diff: List[float] = []
    fv_ref: List[float] = []
    fv_mine: List[float] = []
    for k in shared:
        r, m = bool(ref[k]["success"]), bool(mine[k]["success"])
        table[(r, m)] += 1
        fr, fm = ref[k].get("flowtime_variation"), mine[k].get("flowtime_variation")
        if r and m and fr is not None and fm is not None:
            fv_ref.append(float(fr))
            fv_mine.append(float(fm))
            fv_diff.append(float(fr) - float(fm))
    a, b = table[(True, True)], table[(True, False)]
    c, d = table[(False, True)], table[(False, False)]
    n = len(shared)
    low, high = newcombe_paired_interval(a, b, c, d, confidence)
    fv_mean, fv_low, fv_high = mean_interval(fv_diff, confidence)
    return PairedComparison(
        reference=reference, method=method, confidence=confidence, cases=n,
        both=a, only_reference=b, only_method=c, neither=d,
        reference_success=(a + b) / n if n else math.nan,
        method_success=(a + c) / n if n else math.nan,
        reference_ci=wilson_interval(a + b, n, confidence),
        method_ci=wilson_interval(a + c, n, confidence),
        difference=(b - c) / n if n else math.nan, ci_low=low, ci_high=high,
        mcnemar_p=mcnemar_exact(b, c), verdict=verdict(low, high) if n else NOT_SHOWN,
        fv_n=len(fv_diff), fv_reference=statistics.fmean(fv_ref) if fv_ref else math.nan,
        fv_method=statistics.fmean(fv_mine) if fv_mine else math.nan,
        fv_difference=fv_mean, fv_ci_low=fv_low, fv_ci_high=fv_high,
        fv_verdict=verdict(-fv_high, -fv_low) if len(fv_diff) >= 2 else NOT_SHOWN,
        unpaired=unpaired)


def compare_all(records: Dict[str, Sequence[dict]], reference: str, confidence: float,
                key: str = "case") -> List[PairedComparison]:
    """Compare every other method of ``records`` (``method: records``) with ``reference``."""
    if reference not in records:
        raise ValueError(f"reference {reference!r} is not among {', '.join(records)}")
    return [compare_paired(reference, records[reference], m, recs, confidence, key)
            for m, recs in records.items() if m != reference]
