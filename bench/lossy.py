"""Robots on a lossy network: success, f_v and communication of GAT-GS against GAT-G.

Each episode runs through ``scripts/netns_fleet.sh``: grid_sim and the robots on
``--hosts`` network-namespace hosts over UDP, ``--loss`` per cent of every host's
datagrams dropped in both directions (nftables inside the namespaces only; root).
The case is ``--preset`` case ``i`` of ``--seed``; the methods run the shipped
models under ``--shield`` (default ``pibt``, CS-PIBT; ``idle`` is the paper's), and
the method ``pibt`` the non-learned baseline (no model, no features); a method
``VARIANT/topic`` runs the agents with ``embedding_transport:=topic`` (the
embeddings on the robots' topics instead of in the service replies).  Per (loss,
method) cell: the success rate with its Wilson interval, mean ``f_v`` over the
successes with a t interval, makespan, feature requests sent / failed / timed out, robots lost at
some step, steps per second and the datagrams dropped.  One JSON line per episode
goes to ``OUT/lossy.jsonl`` as soon as it ends; a rerun skips the episodes there
(resumable).  ``--sim-param`` and ``--agent-param`` (``KEY:=VALUE``, repeatable)
go to grid_sim and every agent (e.g. ``step_deadline_s:=2.0``); an episode's line
records them, and a run summarizes only the lines of its own shield and parameters.
``--jobs`` runs that many episodes at once, each on hosts of its own
(under loss an episode mostly waits for resent datagrams; at 0% the episodes share
the CPU, so their step rates are lower than alone).  The Markdown table goes to
stdout and ``OUT/lossy.md``, the figure to ``OUT/lossy.png``.

    sudo python bench/lossy.py --out docs/results/lossy --cases 10
    sudo python bench/lossy.py --out runs/lossy --loss 0 20 --methods gat_gs --cases 3
    sudo python bench/lossy.py --out runs/lossy --methods gat_gs gat_gs/topic --cases 10
    sudo python bench/lossy.py --out runs/lossy_idle --shield idle --preset 28x28_20 --jobs 3
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gatgs_ros.core.arbiter import PIBT, SHIELDS  # noqa: E402
from gatgs_ros.evaluation.aggregation import wilson_interval  # noqa: E402
from gatgs_ros.evaluation.paired import compare_paired, mean_interval  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SCRIPT = REPO / "scripts" / "netns_fleet.sh"
CONFIDENCE = 0.95
DROPPED = re.compile(r"dropped_(?:in|out)=(\d+)")


def episode(args, loss: int, method: str, index: int) -> dict:
    """Run one episode over the hosts; return its JSON line."""
    variant, _, transport = method.partition("/")
    with tempfile.TemporaryDirectory(prefix="gatgs_lossy_") as run_dir:
        cmd = ["bash", str(SCRIPT), "--hosts", str(args.hosts), "--loss", str(loss),
               "--run-dir", run_dir, "--preset", args.preset, "--seed", str(args.seed),
               "--case-index", str(index), "--variant", variant, "--shield", args.shield,
               "--per-process", str(args.per_process), "--timeout", str(args.timeout),
               "--json"]
        if transport:
            cmd += ["--agent-param", f"embedding_transport:={transport}"]
        for flag, params in (("--sim-param", args.sim_param), ("--agent-param", args.agent_param)):
            for param in params:
                cmd += [flag, param]
        began = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - began
        loss_log = Path(run_dir) / "loss.log"
        dropped = sum(map(int, DROPPED.findall(loss_log.read_text()))) \
            if loss_log.is_file() else 0
    line = {"loss": loss, "method": method, "preset": args.preset, "seed": args.seed,
            "shield": args.shield, "params": _params(args), "index": index,
            "code": done.returncode, "wall_s": round(wall, 2), "dropped": dropped}
    try:
        result = json.loads(done.stdout)
    except json.JSONDecodeError:
        line["error"] = (done.stderr.strip().splitlines() or ["no result"])[-1]
        return line
    line.update(success=result["success"], steps=result["steps"],
                makespan=result["makespan"], flowtime=result["flowtime"],
                flowtime_variation=result["flowtime_variation"],
                comm_frequency=result["comm_frequency"], requests=result["requests"],
                lost_robots=len(result["lost_robots"]),
                steps_per_s=result["wall"]["steps_per_s"],
                connect_s=result["wall"]["connect_s"], trajectories=result["paths"])
    return line


def _params(args) -> list:
    """Return the extra node parameters of the run, as each episode's line records them."""
    return [f"sim:{p}" for p in args.sim_param] + [f"agent:{p}" for p in args.agent_param]


def summarize(lines, loss: int, method: str) -> dict:
    """Aggregate one (loss, method) cell.

    ``same_paths`` counts the episodes whose trajectories are those of the same
    case and method at 0% loss.
    """
    mine = [x for x in lines if x["loss"] == loss and x["method"] == method]
    clean = {x["index"]: x.get("trajectories") for x in lines
             if x["loss"] == 0 and x["method"] == method}
    ran = [x for x in mine if "success" in x]
    wins = [x for x in ran if x["success"]]
    low, high = wilson_interval(len(wins), len(mine), CONFIDENCE)
    fvs = [x["flowtime_variation"] for x in wins if x["flowtime_variation"] is not None]
    fv, fv_low, fv_high = mean_interval(fvs, CONFIDENCE) if fvs else (None, None, None)

    def total(key):
        return sum(x["requests"][key] for x in ran)

    rates = [x["steps_per_s"] for x in ran if x["steps_per_s"]]
    return {"loss": loss, "method": method, "episodes": len(mine),
            "no_result": len(mine) - len(ran), "success": len(wins) / max(1, len(mine)),
            "success_low": low, "success_high": high, "fv": fv, "fv_low": fv_low,
            "fv_high": fv_high,
            "makespan": sum(x["makespan"] for x in wins) / max(1, len(wins)),
            "requests_sent": total("sent"), "requests_failed": total("failed"),
            "requests_timed_out": total("timed_out"),
            "lost_robots": sum(x["lost_robots"] for x in ran),
            "steps_per_s": sorted(rates)[len(rates) // 2] if rates else None,
            "dropped": sum(x["dropped"] for x in mine),
            "same_paths": sum(1 for x in ran if clean.get(x["index"]) is not None
                              and x["trajectories"] == clean[x["index"]])}


def _fmt(value, digits=3):
    return "-" if value is None else f"{value:.{digits}f}"


def table(rows) -> str:
    """Return the Markdown table of the cells."""
    out = ["| loss % | method | episodes | success [95% CI] | f_v [95% CI] | makespan "
           "| requests sent / failed / timed out | robots lost | steps/s (median) "
           "| datagrams dropped | paths as at 0% |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(
            f"| {r['loss']} | {r['method']} | {r['episodes']} | {r['success']:.2f} "
            f"[{r['success_low']:.2f}, {r['success_high']:.2f}] | {_fmt(r['fv'])} "
            f"[{_fmt(r['fv_low'])}, {_fmt(r['fv_high'])}] | {r['makespan']:.1f} "
            f"| {r['requests_sent']} / {r['requests_failed']} / {r['requests_timed_out']} "
            f"| {r['lost_robots']} | {_fmt(r['steps_per_s'], 1)} | {r['dropped']} "
            f"| {r['same_paths']} of {r['episodes']} |")
    return "\n".join(out)


def paired(lines, levels, methods, reference="gat_gs", other="gat_g") -> str:
    """Return the Markdown table of ``reference`` against ``other`` on the same cases.

    Per loss level and embedding transport: the paired success difference with
    Newcombe's interval and the exact McNemar p, the mean ``f_v`` difference over
    the cases both solved with its t interval, and the median over the cases of
    the ratio of their step rates.  An episode without a result counts as failed.
    """
    out = ["| loss % | transport | success, GAT-GS - GAT-G [95% CI] | McNemar p "
           "| f_v, GAT-GS - GAT-G [95% CI] (cases) | step rate, GAT-GS / GAT-G (median) |",
           "|---|---|---|---|---|---|"]
    for suffix, transport in (("", "service"), ("/topic", "topic")):
        if reference + suffix not in methods or other + suffix not in methods:
            continue
        for loss in levels:
            def records(method):
                return [{"index": x["index"], "success": bool(x.get("success")),
                         "flowtime_variation": x.get("flowtime_variation"),
                         "rate": x.get("steps_per_s")}
                        for x in lines if x["loss"] == loss and x["method"] == method]
            mine, theirs = records(reference + suffix), records(other + suffix)
            if not mine or not theirs:
                continue
            c = compare_paired(reference, mine, other, theirs, CONFIDENCE, key="index")
            rate = {x["index"]: x["rate"] for x in theirs if x["rate"]}
            ratios = sorted(x["rate"] / rate[x["index"]] for x in mine
                            if x["rate"] and x["index"] in rate)
            out.append(
                f"| {loss} | {transport} | {c.difference:+.3f} [{c.ci_low:+.3f}, "
                f"{c.ci_high:+.3f}] | {c.mcnemar_p:.2g} | {c.fv_difference:+.4f} "
                f"[{c.fv_ci_low:+.4f}, {c.fv_ci_high:+.4f}] ({c.fv_n}) "
                f"| {_fmt(ratios[len(ratios) // 2] if ratios else None, 2)} |")
    return "\n".join(out)


def figure(rows, path: Path) -> None:
    """Success and f_v against loss, one line per method."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.5))
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == method]
        x = [r["loss"] for r in mine]
        axes[0].errorbar(x, [r["success"] for r in mine],
                         yerr=[[r["success"] - r["success_low"] for r in mine],
                               [r["success_high"] - r["success"] for r in mine]],
                         marker="o", capsize=3, label=method)
        fv = [(r["loss"], r["fv"]) for r in mine if r["fv"] is not None]
        if fv:
            axes[1].plot(*zip(*fv), marker="o", label=method)
        rate = [(r["loss"], r["steps_per_s"]) for r in mine if r["steps_per_s"]]
        if rate:
            axes[2].semilogy(*zip(*rate), marker="o", label=method)
    axes[0].set(xlabel="datagrams dropped per host (%)", ylabel="success rate", ylim=(0, 1.05))
    axes[1].set(xlabel="datagrams dropped per host (%)", ylabel="mean f_v (successes)")
    axes[2].set(xlabel="datagrams dropped per host (%)", ylabel="steps per second (median)")
    for ax in axes:
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    """Run (or resume) the cells, then write the table and the figure."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="results folder (reused to resume)")
    ap.add_argument("--loss", nargs="+", type=int, default=[0, 10, 20, 30])
    ap.add_argument("--methods", nargs="+", default=["gat_gs", "gat_g"])
    ap.add_argument("--preset", default="20x20_10")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cases", type=int, default=10)
    ap.add_argument("--hosts", type=int, default=3)
    ap.add_argument("--per-process", type=int, default=5)
    ap.add_argument("--shield", choices=SHIELDS, default=PIBT)
    ap.add_argument("--timeout", type=int, default=900, help="seconds an episode may take")
    ap.add_argument("--jobs", type=int, default=1, help="episodes run at once")
    ap.add_argument("--sim-param", action="append", default=[], metavar="KEY:=VALUE")
    ap.add_argument("--agent-param", action="append", default=[], metavar="KEY:=VALUE")
    args = ap.parse_args(argv)
    if os.geteuid() != 0:
        print("lossy.py: error: needs root (network namespaces)", file=sys.stderr)
        return 2
    if any(":=" not in p for p in args.sim_param + args.agent_param):
        print("lossy.py: error: --sim-param and --agent-param take KEY:=VALUE", file=sys.stderr)
        return 2
    if args.cases <= 0 or args.jobs <= 0 or any(not 0 <= p <= 100 for p in args.loss):
        print("lossy.py: error: --cases and --jobs must be positive, --loss 0..100",
              file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    store = out / "lossy.jsonl"
    lines = [json.loads(x) for x in store.read_text().splitlines()] if store.is_file() else []
    lines = [x for x in lines if x["preset"] == args.preset and x["seed"] == args.seed
             and x.get("shield", PIBT) == args.shield and x.get("params", []) == _params(args)]
    done = {(x["loss"], x["method"], x["index"]) for x in lines}
    todo = [(loss, method, index) for loss in args.loss for method in args.methods
            for index in range(args.cases) if (loss, method, index) not in done]
    lock = threading.Lock()
    with store.open("a") as fh:
        def run(cell):
            line = episode(args, *cell)
            with lock:
                fh.write(json.dumps(line, separators=(",", ":")) + "\n")
                fh.flush()
                lines.append(line)
                print(f"loss {line['loss']}% {line['method']} case {line['index']}: "
                      f"{'success' if line.get('success') else line.get('error', 'failed')}"
                      f" in {line['wall_s']} s", file=sys.stderr, flush=True)

        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            list(pool.map(run, todo))
    rows = [summarize(lines, loss, method) for loss in args.loss for method in args.methods]
    text = (f"bench/lossy.py, {time.strftime('%Y-%m-%d')}, {args.hosts} hosts, "
            f"{args.preset} seed {args.seed}, shield {args.shield}, {args.cases} cases a "
            f"cell, shipped models{''.join(', ' + p for p in _params(args))}\n\n"
            + table(rows) + "\n")
    pairs = paired(lines, args.loss, args.methods)
    if pairs.count("\n") > 1:
        text += "\nGAT-GS against GAT-G on the same cases:\n\n" + pairs + "\n"
    (out / "lossy.md").write_text(text)
    figure(rows, out / "lossy.png")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
