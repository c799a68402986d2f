#!/usr/bin/env bash
# Table 2 of the paper through the ROS runtime: communication frequency of GAT-GS
# and GAT-G on the 50x50 presets, counted by grid_sim from the agents' reports.
#
#   measure_comm.sh [--presets "50x50_20 50x50_30 ..."] [--cases N] [--seed S]
#                   [--model-gs PATH] [--model-g PATH] [--per-process K|auto]
#                   [--time-limit STEPS] [--shield idle|pibt] [--out DIR]
#
# Case i of a preset is case_index i of `--preset P --seed S` (the cases of
# `gatgs cases` and `gatgs bench`).  Each episode runs through run_episode.sh (its
# own ROS domain, loopback only); the communication frequency of an episode is
# the number of feature transfers j -> i over all steps and robots, and the table
# shows its mean over the cases beside the paper's numbers.  Defaults: the six
# presets of Table 2, 1 case each, the shipped models (else untrained ones), the
# shield of config/sim.yaml (--shield idle: the paper's).
# Results (one JSON per episode, table2.md) go to --out (default: a temp folder).
set -uo pipefail

usage() { sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
die() { echo "measure_comm.sh: $*" >&2; exit 2; }

here=$(cd "$(dirname "$0")" && pwd)
presets="50x50_20 50x50_30 50x50_40 50x50_50 50x50_60 50x50_100"
cases=1 seed=0 model_gs="" model_g="" per_process=auto time_limit="" shield="" out=""
while [ $# -gt 0 ]; do
  case "$1" in
    --presets) presets=$2; shift 2 ;;
    --cases) cases=$2; shift 2 ;;
    --seed) seed=$2; shift 2 ;;
    --model-gs) model_gs=$2; shift 2 ;;
    --model-g) model_g=$2; shift 2 ;;
    --per-process) per_process=$2; shift 2 ;;
    --time-limit) time_limit=$2; shift 2 ;;
    --shield) shield=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    -h|--help) usage ;;
    *) die "unknown option $1 (--help lists them)" ;;
  esac
done
[[ "$cases" =~ ^[0-9]+$ && "$cases" -ge 1 ]] || die "--cases must be >= 1"
out=${out:-$(mktemp -d "${TMPDIR:-/tmp}/gatgs_comm.XXXXXX")}
mkdir -p "$out"

child=""
stop() { [ -n "$child" ] && kill -TERM "$child" 2>/dev/null && wait "$child"; exit "$1"; }
trap 'stop 130' INT
trap 'stop 143' TERM

for preset in $presets; do
  for ((i = 0; i < cases; i++)); do
    for variant in gat_gs gat_g; do
      model=$model_gs
      [ "$variant" = gat_g ] && model=$model_g
      args=(--preset "$preset" --seed "$seed" --case-index "$i" --variant "$variant"
            --per-process "$per_process" --run-dir "$out/run_${preset}_${i}_${variant}"
            --result "$out/${preset}_${i}_${variant}.json")
      [ -n "$model" ] && args+=(--model "$model")
      [ -n "$time_limit" ] && args+=(--time-limit "$time_limit")
      [ -n "$shield" ] && args+=(--shield "$shield")
      echo "measure_comm.sh: $preset case $i $variant" >&2
      bash "$here/run_episode.sh" "${args[@]}" > /dev/null &
      child=$!
      wait "$child"
      code=$?
      child=""
      [ "$code" -le 1 ] || die "run_episode.sh failed ($code) on $preset case $i $variant"
    done
  done
done

python - "$out" "$cases" $presets <<'EOF' | tee "$out/table2.md"
import json, sys
from pathlib import Path
from gatgs_ros.config import load_config

out, cases, presets = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3:]
paper = load_config("bench").get("paper", {}).get("table2", {})
print("| M | GAT-GS | GAT-G | GAT-GS / GAT-G | paper GAT-GS | paper GAT-G | paper ratio "
      "| success GAT-GS / GAT-G | cross-check |")
print("|---|---|---|---|---|---|---|---|---|")
ratios = []
for preset in presets:
    row = {}
    for variant in ("gat_gs", "gat_g"):
        results = [json.loads((out / f"{preset}_{i}_{variant}.json").read_text())
                   for i in range(cases)]
        row[variant] = (sum(r["comm_frequency"] for r in results) / cases,
                        sum(r["success"] for r in results) / cases,
                        all(r["cross_check"]["consistent"] for r in results))
    gs, g = row["gat_gs"][0], row["gat_g"][0]
    ratio = gs / g if g else float("nan")
    ratios.append(ratio)
    ref = paper.get(preset, {})
    ref_gs, ref_g = ref.get("gat_gs"), ref.get("gat_g")
    ref_ratio = f"{ref_gs / ref_g:.3f}" if ref_gs and ref_g else "-"
    agents = preset.split("_")[-1]
    print(f"| {agents} | {gs:.1f} | {g:.1f} | {ratio:.3f} | {ref_gs or '-'} | {ref_g or '-'} "
          f"| {ref_ratio} | {row['gat_gs'][1]:.2f} / {row['gat_g'][1]:.2f} "
          f"| {'consistent' if row['gat_gs'][2] and row['gat_g'][2] else 'MISMATCH'} |")
mean = sum(ratios) / len(ratios)
print(f"\nGAT-GS communicates {100 * (1 - mean):.0f}% less than GAT-G on average "
      f"({cases} case(s) per preset; the paper: 70% less).")
EOF
echo "measure_comm.sh: episodes and table2.md in $out" >&2
