#!/usr/bin/env bash
# Train on a machine with a CUDA GPU that has Python, torch, numpy, PyYAML, tqdm
# and matplotlib but no ROS and no venv: regenerate the expert dataset there
# (every core), train within a time budget, and leave the run folder where it
# can be copied back.  `gatgs train ... --resume` continues that folder on any
# machine, CPU or GPU (docs/training.md).
#
#   bash tools/train_on_gpu.sh [--variant gat_gs] [--data-preset paper]
#       [--train-preset paper] [--minutes 8] [--run FOLDER] [--out FOLDER]
#
#   --run FOLDER   an earlier run folder to continue (copied into --out first)
#   --out FOLDER   where the run goes (default: $OUT/<variant> when $OUT is set,
#                  else runs/gpu_<variant>)
set -euo pipefail

variant=gat_gs data_preset=paper train_preset=paper minutes=8 run="" out=""
die() { echo "train_on_gpu.sh: $*" >&2; exit 2; }
while [ $# -gt 0 ]; do
    [ $# -ge 2 ] || die "$1 needs a value"
    case "$1" in
        --variant) variant=$2 ;;
        --data-preset) data_preset=$2 ;;
        --train-preset) train_preset=$2 ;;
        --minutes) minutes=$2 ;;
        --run) run=$2 ;;
        --out) out=$2 ;;
        *) die "unknown option $1" ;;
    esac
    shift 2
done
[[ $minutes =~ ^[0-9]+([.][0-9]+)?$ ]] || die "--minutes must be a positive number, got $minutes"
[ -z "$run" ] || [ -f "$run/run.json" ] || die "--run $run holds no run (no run.json)"

cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
py=${PYTHON:-python3}
"$py" -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 1)" \
    || die "no CUDA device visible to $py (torch: $("$py" -c 'import torch; print(torch.__version__)'))"
gatgs() { "$py" -m gatgs_ros.cli.main "$@"; }

out=${out:-${OUT:+$OUT/$variant}}
out=${out:-runs/gpu_$variant}
data=data/$data_preset
echo "dataset $data_preset -> $data"
gatgs dataset --out "$data" --preset "$data_preset" --no-progress
resume=()
if [ -n "$run" ]; then
    mkdir -p "$out"
    cp -r "$run"/. "$out"/
    resume=(--resume)
fi
echo "training $variant ($train_preset) on cuda for about $minutes min -> $out"
# The time budget stops after the epoch that passes it, state saved.
gatgs train --variant "$variant" --data "$data" --preset "$train_preset" --device cuda \
    --threads "$(nproc)" --time-budget-min "$minutes" --out "$out" --no-progress "${resume[@]}"
ls -l "$out"
