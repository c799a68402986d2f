"""``summary.csv``, ``table2.md`` and ``report.md`` from one aggregate, through one formatter.

Every number is turned into text once, by :func:`format_summary`, with the
decimals of ``config/bench.yaml``; the CSV and both markdown files print those
strings, so the report can never disagree with the CSV.  An undefined value
(no successful case for ``f_v``, one value for a std) is an empty CSV cell and
``-`` in markdown.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

from gatgs_ros.presets import CATEGORY_1, CATEGORY_2, DENSE, PRESETS

from .aggregation import COLUMNS, PairedFlowtime, Summary, communication_ratio
from .rows import row_label

MISSING = "-"
CSV_COLUMNS = ("preset", "category", "agents", "method", "label") + COLUMNS[2:]
# Which decimals (config/bench.yaml ``decimals:``) each CSV column uses.
_KIND = {"success_rate": "rate", "ci_low": "rate", "ci_high": "rate",
         "fv_mean": "flowtime_variation", "fv_std": "flowtime_variation",
         "cf_mean": "communication", "cf_mean_success": "communication",
         "makespan_mean": "makespan", "soc_ratio_mean": "ratio",
         "wall_total_s": "wall_s", "wall_mean_s": "wall_s",
         "cpu_total_s": "wall_s"}


def fmt(value, decimals: int) -> str:
    """Format a number with ``decimals`` decimals; ``""`` for ``None`` or NaN."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return f"{value:.{decimals}f}"


def category(preset: str) -> str:
    """``"1"``, ``"2"``, ``"dense"`` or ``""``: the group of ``preset`` (Table 1, dense)."""
    if preset in CATEGORY_1 or preset in CATEGORY_2:
        return "1" if preset in CATEGORY_1 else "2"
    return "dense" if preset in DENSE else ""


def format_summary(summary: Summary, config: dict) -> Dict[str, str]:
    """One CSV row: every field of ``summary`` as the text all outputs print."""
    decimals = config["decimals"]
    row = {"preset": summary.preset, "category": category(summary.preset),
           "agents": str(PRESETS[summary.preset].num_agents) if summary.preset in PRESETS
           else "", "method": summary.method,
           "label": row_label(summary.method, config)}
    for name, value in summary.as_dict().items():
        if name in ("preset", "method"):
            continue
        row[name] = fmt(value, int(decimals[_KIND[name]])) if name in _KIND else str(value)
    return row


def write_csv(path: Path, rows: Sequence[Dict[str, str]]) -> Path:
    """Write the formatted rows as ``summary.csv``."""
    with Path(path).open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return Path(path)


def _md(text: str) -> str:
    return text if text else MISSING


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> List[str]:
    lines = ["| " + " | ".join(header) + " |",
             "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(_md(c) for c in row) + " |" for row in rows]
    return lines


RESULT_HEADER = ("Preset", "Method", "Cases", "Success", "95% CI", "f_v mean", "f_v std",
                 "f_v n", "c_f / case", "Makespan", "SoC / LB", "Wall s", "CPU s")


def result_cells(row: Dict[str, str]) -> List[str]:
    """One row of a report results table, from a formatted CSV row."""
    ci = f"[{row['ci_low']}, {row['ci_high']}]" if row["ci_low"] else ""
    return [row["preset"], row["label"], row["cases"], row["success_rate"], ci,
            row["fv_mean"], row["fv_std"], row["fv_n"], row["cf_mean"],
            row["makespan_mean"], row["soc_ratio_mean"], row["wall_total_s"],
            row["cpu_total_s"]]


def table2_rows(summaries: Sequence[Summary], config: dict) -> List[List[str]]:
    """Rows of Table 2 (category 2 presets): ``M``, ours (method, baseline, ratio), the paper's."""
    paper = config["paper"]
    dec = config["decimals"]
    ours = communication_ratio(summaries, paper["method"], paper["baseline"])
    presets = [p for p in dict.fromkeys(s.preset for s in summaries)
               if p in ours and (p in CATEGORY_2 or p in paper["table2"])]
    rows = []
    for preset in presets:
        value, base, ratio = ours[preset]
        ref = paper["table2"].get(preset)
        ref_cells = ["", "", ""]
        if ref:
            a, b = float(ref[paper["method"]]), float(ref[paper["baseline"]])
            ref_cells = [fmt(a, dec["communication"]), fmt(b, dec["communication"]),
                         fmt(a / b, dec["ratio"])]
        agents = str(PRESETS[preset].num_agents) if preset in PRESETS else ""
        rows.append([preset, agents, fmt(value, dec["communication"]),
                     fmt(base, dec["communication"]), fmt(ratio, dec["ratio"])] + ref_cells)
    return rows


def table2_markdown(summaries: Sequence[Summary], config: dict) -> List[str]:
    """Table 2 of the paper with ours beside it, as markdown lines."""
    paper = config["paper"]
    a = row_label(paper["method"], config)
    b = row_label(paper["baseline"], config)
    rows = table2_rows(summaries, config)
    if not rows:
        return [f"Table 2 needs {a} and {b} on a category 2 preset (50x50)."]
    header = ("Preset", "M", f"{a} c_f", f"{b} c_f", f"{a}/{b}",
              f"paper {a}", f"paper {b}", f"paper {a}/{b}")
    return _table(header, rows)


def _ratio_mean(rows: Sequence[Sequence[str]], column: int) -> Optional[float]:
    values = [float(r[column]) for r in rows if r[column]]
    return sum(values) / len(values) if values else None


def claims(summaries: Sequence[Summary], config: dict) -> List[List[str]]:
    """Set the paper's section 5.4 statements beside ours: claim, paper, ours, holds."""
    paper = config["paper"]
    dec = config["decimals"]
    method = paper["method"]
    label = row_label(method, config)
    by = {(s.preset, s.method): s for s in summaries}
    out = []

    def span(values, kind):
        if not values:
            return ""
        return f"{fmt(min(values), dec[kind])} - {fmt(max(values), dec[kind])}"

    def verdict(ok):
        return "" if ok is None else ("yes" if ok else "no")

    cat1 = [by[(p, method)] for p in CATEGORY_1 if (p, method) in by]
    rates = [s.success_rate for s in cat1]
    fvs = [s.fv_mean for s in cat1 if not math.isnan(s.fv_mean)]
    out.append([f"{label} success, category 1 (min - max)",
                f"~ {fmt(paper['category_1_success'], dec['rate'])}", span(rates, "rate"), ""])
    out.append([f"{label} f_v, category 1 (min - max)",
                f"< {fmt(paper['category_1_fv_max'], dec['flowtime_variation'])}",
                span(fvs, "flowtime_variation"),
                verdict(max(fvs) < paper["category_1_fv_max"] if fvs else None)])
    top = by.get((paper["category_2_highest"], method))
    out.append([f"{label} success, {paper['category_2_highest']}",
                f"> {fmt(paper['category_2_success_min'], dec['rate'])}",
                fmt(top.success_rate, dec["rate"]) if top else "",
                verdict(top.success_rate > paper["category_2_success_min"] if top else None)])
    out.append([f"{label} f_v, {paper['category_2_highest']}",
                f"~ {fmt(paper['category_2_fv'], dec['flowtime_variation'])}",
                fmt(top.fv_mean, dec["flowtime_variation"]) if top else "", ""])
    rows = table2_rows(summaries, config)
    ours, theirs = _ratio_mean(rows, 4), _ratio_mean(rows, 7)
    theirs_text = f"~ {fmt(paper['communication_reduction'], dec['ratio'])}"
    if theirs is not None:
        theirs_text += f" (Table 2: {fmt(1.0 - theirs, dec['ratio'])})"
    out.append([f"c_f reduction of {label} against "
                f"{row_label(paper['baseline'], config)} "
                "(1 - mean ratio, Table 2 presets)", theirs_text,
                fmt(1.0 - ours, dec["ratio"]) if ours is not None else "", ""])
    return out


CONVENTIONS = """\
* Cases the expert (ECBS) did not solve are left out of every method, the expert row too.
* Success rate: successful cases / cases, with a two-sided {confidence:.0%} Wilson score
  interval. A case succeeds when every agent is at its goal within the time limit,
  {factor:g} x the expert's makespan.
* f_v = (E - E*) / E* with E the flowtime (sum of arrival steps): over the successful
  cases only; mean, sample standard deviation (n - 1) and their count n.
* c_f: features received per case (summed over steps and agents; the GNN's rounds each
  count), mean over all cases including the failed ones, which communicate until the
  time limit. summary.csv also has the mean over the successful cases.
* Makespan: mean over the successful cases. Wall s / CPU s: total rollout seconds of
  the method on the preset, wall clock and CPU (the expert: solve seconds).
"""


def baseline_markdown(paired: Sequence[PairedFlowtime], config: dict) -> List[str]:
    """Return the learned rows under CS-PIBT against the non-learned PIBT row: table, tally."""
    dec = config["decimals"]
    rows = [[p.preset, row_label(p.method, config), str(p.both),
             fmt(p.flowtime, dec["makespan"]), fmt(p.baseline_flowtime, dec["makespan"]),
             fmt(p.ratio, dec["ratio"])] for p in paired]
    lines = ["Mean flowtime on the cases both the method and PIBT solved; ratio < 1: the "
             "learned policy is faster.", ""]
    lines += _table(("Preset", "Method", "Both solved", "Flowtime", "PIBT flowtime", "Ratio"),
                    rows)
    lines.append("")
    for method in dict.fromkeys(p.method for p in paired):
        mine = [p for p in paired if p.method == method and p.both]
        wins = sum(p.ratio < 1.0 for p in mine)
        lines.append(f"* {row_label(method, config)}: lower flowtime than PIBT on {wins} of "
                     f"{len(mine)} presets")
    return lines


def report_markdown(rows: Sequence[Dict[str, str]], summaries: Sequence[Summary],
                    excluded: Dict[str, List[Tuple[str, str]]], manifest: dict,
                    config: dict, paired: Sequence[PairedFlowtime] = ()) -> str:
    """Return the whole ``report.md``."""
    files = config["files"]
    lines = ["# GAT-GS benchmark: our numbers beside the paper's (section 5)", ""]
    lines += _run_lines(manifest)
    lines += ["", "## Cases the expert did not solve", ""]
    if not manifest.get("solve_expert", True):
        lines.append("The expert was not run: every case is scored, f_v is left empty.")
    elif any(excluded.values()):
        lines += _table(("Preset", "Cases left out", "Which (reason)"),
                        [[p, str(len(v)), ", ".join(f"{c} ({r})" for c, r in v)]
                         for p, v in excluded.items() if v])
    else:
        lines.append(f"None: the expert solved all {manifest['expert_cases']} cases.")
    sections = (("Category 1: same robot density (Fig. 7 a, c)", "1"),
                ("Category 2: varying robot density on 50x50 (Fig. 7 b, d)", "2"),
                ("Dense fleets", "dense"), ("Other presets", ""))
    for title, cat in sections:
        chosen = [r for r in rows if r["category"] == cat]
        if chosen:
            lines += ["", f"## {title}", ""]
            lines += _table(RESULT_HEADER, [result_cells(r) for r in chosen])
    # The paper's statements, Table 2 and Fig. 7 are about Table 1's presets only.
    paper = any(r["category"] in ("1", "2") for r in rows)
    if paper:
        lines += ["", "## Against the paper", ""]
        lines += _table(("Statement (section 5.4)", "Paper", "Ours", "Holds"),
                        claims(summaries, config))
    if paired:
        lines += ["", "## Against PIBT without learning (CS-PIBT rows)", ""]
        lines += baseline_markdown(paired, config)
    if paper:
        lines += ["", "## Table 2: communication frequency", ""]
        lines += table2_markdown(summaries, config)
        lines += ["", "## Figures", "", f"![Fig. 7]({files['fig7']})", ""]
        lines += [f"* [{name}]({path})" for name, path in files["fig7_panels"].items()]
    lines += ["", "## Conventions", "",
              CONVENTIONS.format(confidence=float(config["confidence"]),
                                 factor=float(manifest["time_limit_factor"])).rstrip()]
    return "\n".join(lines) + "\n"


def _run_lines(manifest: dict) -> List[str]:
    lines = [f"* Presets: {', '.join(manifest['presets'])}",
             f"* Cases per preset: {manifest['cases']}, seed {manifest['seed']}, "
             + (f"horizon {manifest['horizon']} steps" if manifest.get("horizon")
                else f"time limit {manifest['time_limit_factor']:g} x expert makespan"),
             f"* Expert: {manifest['expert_model']} "
             f"({manifest['expert_solved']} of {manifest['expert_cases']} cases solved)"
             if manifest.get("solve_expert", True) else "* Expert: not run"]
    if manifest["untrained"]:
        lines.append("* **Models: untrained (seeded random weights) - a smoke run, "
                     "not a result.**")
    else:
        for m, s in manifest["models"].items():
            where = f"`{s['file']}`" if s["file"] else "no model"
            lines.append(f"* {m}: {where} ({s['id']})")
    runs = manifest.get("runs", [])
    if runs:
        last = runs[-1]
        lines.append(f"* This run: {last['wall_s']:.0f} s wall on {last['workers']} "
                     f"worker(s), {last['episodes_run']} episodes run "
                     f"({len(runs)} run(s) into this folder"
                     + (f": {sum(r['wall_s'] for r in runs):.0f} s, "
                        f"{sum(r['episodes_run'] for r in runs)} episodes in all)"
                        if len(runs) > 1 else ")"))
    return lines


def write_outputs(out: Path, summaries: Sequence[Summary],
                  excluded: Dict[str, List[Tuple[str, str]]], manifest: dict,
                  config: dict, paired: Sequence[PairedFlowtime] = ()) -> List[Path]:
    """Write ``summary.csv``, ``table2.md`` and ``report.md`` into ``out``; return the paths."""
    files = config["files"]
    out = Path(out)
    rows = [format_summary(s, config) for s in summaries]
    csv_path = write_csv(out / files["summary"], rows)
    table2 = out / files["table2"]
    table2.write_text("# Table 2: communication frequency per case\n\n"
                      + "\n".join(table2_markdown(summaries, config)) + "\n")
    report = out / files["report"]
    report.write_text(report_markdown(rows, summaries, excluded, manifest, config, paired))
    return [csv_path, table2, report]


LIFELONG_COLUMNS = ("preset", "agents", "method", "label", "cases", "throughput_mean",
                    "ci_low", "ci_high", "goals_mean", "cf_mean", "wall_mean_s")


def write_lifelong(out: Path, rows: Sequence[dict], manifest: dict,
                   config: dict) -> List[Path]:
    """Write ``lifelong.csv`` and ``report.md`` of a lifelong run; return the paths."""
    files, decimals = config["files"], config["decimals"]
    out = Path(out)
    text_rows = []
    for row in rows:
        text = {"preset": row["preset"], "agents": str(row["agents"]),
                "method": row["method"], "label": row_label(row["method"], config),
                "cases": str(row["cases"])}
        for name in ("throughput_mean", "ci_low", "ci_high"):
            text[name] = fmt(row[name], int(decimals["ratio"]))
        text["goals_mean"] = fmt(row["goals_mean"], 1)
        text["cf_mean"] = fmt(row["cf_mean"], int(decimals["communication"]))
        text["wall_mean_s"] = fmt(row["wall_mean_s"], int(decimals["wall_s"]))
        text_rows.append(text)
    csv_path = out / files["lifelong"]
    with csv_path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=LIFELONG_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(text_rows)
    pct = round(100 * float(config["confidence"]))
    lines = ["# Lifelong fleets: throughput (goals reached per step)", ""]
    lines += _run_lines(manifest)
    lines += [f"* Tasks: the seeded task stream, seed {manifest['task_seed']} "
              "(gatgs_ros.core.tasks)", ""]
    lines += _table(("Preset", "Robots", "Method", "Cases", "Goals / step", f"{pct}% CI",
                     "Goals / case", "c_f / case", "Wall s / case"),
                    [[r["preset"], r["agents"], r["label"], r["cases"], r["throughput_mean"],
                      f"[{r['ci_low']}, {r['ci_high']}]" if r["ci_low"] else "",
                      r["goals_mean"], r["cf_mean"], r["wall_mean_s"]] for r in text_rows])
    lines += ["", f"Intervals: the mean over cases +- z x its standard error ({pct}%).",
              f"![throughput]({files['throughput']})", ""]
    report = out / files["report"]
    report.write_text("\n".join(lines))
    return [csv_path, report]
