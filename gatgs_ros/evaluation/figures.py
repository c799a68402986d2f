"""Fig. 7 of the paper from the aggregate: success rate and f_v against the presets.

Panels as in the paper: (a) success, category 1; (b) success, category 2;
(c) f_v, category 1; (d) f_v, category 2.  One line per learned method (the
expert's row is 1 and 0 by definition and left out), the success rate's Wilson
interval as error bars (methods dodged sideways), and the paper's statements of
section 5.4 as grey dashed references.  Written once as a 2 x 2 figure and once
per panel.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import List, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 (the backend must be chosen first)

from gatgs_ros.presets import CATEGORY_1, CATEGORY_2, PRESETS  # noqa: E402

from .aggregation import Summary  # noqa: E402
from .rows import ROW_SEP, row_label  # noqa: E402

PANELS = (("success_cat1", "success", CATEGORY_1, "(a)"),
          ("success_cat2", "success", CATEGORY_2, "(b)"),
          ("fv_cat1", "fv", CATEGORY_1, "(c)"),
          ("fv_cat2", "fv", CATEGORY_2, "(d)"))


def _tick(preset: str, category_2: bool) -> str:
    p = PRESETS[preset]
    return f"M={p.num_agents}" if category_2 else f"{p.height}x{p.width}\nM={p.num_agents}"


def _references(ax, kind: str, presets: Sequence[str], category_2: bool, config: dict):
    paper = config["paper"]
    style = dict(config["figures"]["reference_style"])
    if not category_2:
        value = paper["category_1_success"] if kind == "success" else paper["category_1_fv_max"]
        word = "~" if kind == "success" else "<"
        ax.axhline(value, label=f"paper {word} {value:g}", **style)
    elif paper["category_2_highest"] in presets:
        value = paper["category_2_success_min"] if kind == "success" else paper["category_2_fv"]
        word = ">" if kind == "success" else "~"
        x = presets.index(paper["category_2_highest"])
        ax.plot([x], [value], marker="_", markersize=18, linestyle="none",
                color=style["color"], label=f"paper {word} {value:g}")


def draw_panel(ax, kind: str, category: Sequence[str], summaries: Sequence[Summary],
               config: dict, tag: str = "") -> None:
    """Draw one panel of Fig. 7 on ``ax``."""
    expert = config["expert_method"]
    fig_cfg = config["figures"]
    present = {s.preset for s in summaries}
    presets = [p for p in category if p in present]
    category_2 = category is CATEGORY_2
    what = "success rate" if kind == "success" else "flowtime variation f_v"
    where = "varying robot density (50x50)" if category_2 else "same robot density"
    ax.set_title(f"{tag} {what}, {where}".strip(), fontsize="medium")
    if not presets:
        ax.text(0.5, 0.5, "no preset of this category in the run", ha="center",
                va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return
    xs = list(range(len(presets)))
    methods = list(dict.fromkeys(s.method for s in summaries if s.method != expert))
    by = {(s.preset, s.method): s for s in summaries}
    # One colour per variant, in both shields; CS-PIBT rows dashed with squares.
    variants = list(dict.fromkeys(m.partition(ROW_SEP)[0] for m in methods))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, method in enumerate(methods):
        rows = [by.get((p, method)) for p in presets]
        label = row_label(method, config)
        variant, _, shield = method.partition(ROW_SEP)
        style = {"color": colours[variants.index(variant) % len(colours)],
                 "marker": "s" if shield else "o",
                 "linestyle": "--" if shield else "-"}
        # Methods side by side around each preset, so their intervals stay apart.
        shifted = [x + (k - (len(methods) - 1) / 2.0) * fig_cfg["dodge"] for x in xs]
        if kind == "success":
            ys = [r.success_rate if r else math.nan for r in rows]
            low = [y - r.ci_low if r else math.nan for y, r in zip(ys, rows)]
            high = [r.ci_high - y if r else math.nan for y, r in zip(ys, rows)]
            ax.errorbar(shifted, ys, yerr=[low, high], markersize=fig_cfg["marker_size"],
                        capsize=fig_cfg["capsize"], label=label, **style)
        else:
            ys = [r.fv_mean if r else math.nan for r in rows]
            ax.plot(shifted, ys, markersize=fig_cfg["marker_size"], label=label, **style)
    _references(ax, kind, presets, category_2, config)
    ax.set_xticks(xs)
    ax.set_xticklabels([_tick(p, category_2) for p in presets], fontsize="small")
    ax.set_ylabel("success rate" if kind == "success" else "f_v")
    if kind == "success":
        ax.set_ylim(-0.02, 1.02)
    ax.grid(True, alpha=0.3)
    # beside the axes: 16 rows inside would cover the CS-PIBT lines near 1.0
    ax.legend(fontsize="x-small", loc="upper left", bbox_to_anchor=(1.01, 1.0),
              borderaxespad=0.0)


def write_figures(out: Path, summaries: Sequence[Summary], config: dict) -> List[Path]:
    """Write the 2 x 2 Fig. 7 and its four panels into ``out``; return the paths."""
    out = Path(out)
    fig_cfg = config["figures"]
    files = config["files"]
    width, height = fig_cfg["panel_size"]
    written = []
    fig, axes = plt.subplots(2, 2, figsize=(2 * width, 2 * height))
    for ax, (_, kind, category, tag) in zip(axes.flat, PANELS):
        draw_panel(ax, kind, category, summaries, config, tag)
    fig.tight_layout()
    path = out / files["fig7"]
    fig.savefig(path, dpi=fig_cfg["dpi"], bbox_inches="tight")
    plt.close(fig)
    written.append(path)
    for name, kind, category, tag in PANELS:
        fig, ax = plt.subplots(figsize=(width, height))
        draw_panel(ax, kind, category, summaries, config, tag)
        fig.tight_layout()
        path = out / files["fig7_panels"][name]
        fig.savefig(path, dpi=fig_cfg["dpi"], bbox_inches="tight")
        plt.close(fig)
        written.append(path)
    return written


def write_throughput(out: Path, rows: Sequence[dict], config: dict) -> List[Path]:
    """Throughput against robots, one line per method and map kind, with its intervals."""
    fig_cfg = config["figures"]
    fig, ax = plt.subplots(figsize=tuple(fig_cfg["panel_size"]))
    groups: dict = {}
    for row in rows:
        kind = PRESETS[row["preset"]].map if row["preset"] in PRESETS else ""
        groups.setdefault((row["method"], kind), []).append(row)
    for (method, kind), mine in groups.items():
        mine = sorted(mine, key=lambda r: r["agents"])
        xs = [r["agents"] for r in mine]
        ys = [r["throughput_mean"] for r in mine]
        err = [[y - r["ci_low"] for y, r in zip(ys, mine)],
               [r["ci_high"] - y for y, r in zip(ys, mine)]]
        ax.errorbar(xs, ys, yerr=err, marker="s" if kind == "random" else "o",
                    markersize=fig_cfg["marker_size"], capsize=fig_cfg["capsize"],
                    label=f"{row_label(method, config)} ({kind} maps)")
    ax.set_xlabel("robots")
    ax.set_ylabel("goals reached per step")
    ax.set_title("lifelong throughput", fontsize="medium")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="x-small")
    fig.tight_layout()
    path = Path(out) / config["files"]["throughput"]
    fig.savefig(path, dpi=fig_cfg["dpi"], bbox_inches="tight")
    plt.close(fig)
    return [path]
