#!/usr/bin/env bash
# Start N agent nodes (robots 0..N-1), as N processes or K robots per process.
#
#   spawn_agents.sh N [--per-process K] [--ids 3,5,8] [--run-dir DIR] [-- AGENT_ROS_ARGS...]
#
# Everything after `--` goes to every agent after `--ros-args` (e.g. `-p preset:=20x20_10
# -p model:=untrained`).  Each process logs to DIR/agents_<first id>.log when --run-dir
# is given (else to this terminal) and DIR/agent_pids lists "PID ID,ID,...".
# Runs until every agent has exited.  An agent that exits with 2 (bad parameters)
# stops all the others and this script exits 2; an agent that dies otherwise (killed,
# crashed) is reported and the rest go on, as robots of a fleet would.  Ctrl-C or
# SIGTERM stops every agent it started.
set -uo pipefail

usage() { sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }

[ $# -ge 1 ] || usage
case "$1" in -h|--help) usage ;; esac
count=$1; shift
per_process=1
ids=""
run_dir=""
while [ $# -gt 0 ]; do
  case "$1" in
    --per-process) per_process=$2; shift 2 ;;
    --ids) ids=$2; shift 2 ;;
    --run-dir) run_dir=$2; shift 2 ;;
    --) shift; break ;;
    -h|--help) usage ;;
    *) echo "spawn_agents.sh: unknown option $1" >&2; usage ;;
  esac
done
agent_args=("$@")
[[ "$count" =~ ^[0-9]+$ && "$count" -ge 1 ]] || { echo "spawn_agents.sh: N must be >= 1" >&2; exit 2; }
[[ "$per_process" =~ ^[0-9]+$ && "$per_process" -ge 1 ]] \
  || { echo "spawn_agents.sh: --per-process must be >= 1" >&2; exit 2; }

if ! command -v agent >/dev/null 2>&1; then
  # shellcheck source=env.sh
  source "$(dirname "$0")/env.sh"
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}

if [ -n "$ids" ]; then
  IFS=, read -r -a all_ids <<< "$ids"
else
  all_ids=()
  for ((i = 0; i < count; i++)); do all_ids+=("$i"); done
fi
[ -n "$run_dir" ] && mkdir -p "$run_dir" && : > "$run_dir/agent_pids"

pids=()
runs() {  # true while process $1 runs (an exited child not yet reaped is a zombie: no)
  local state
  state=$(awk '/^State:/ { print $2; exit }' "/proc/$1/status" 2>/dev/null)
  [ -n "$state" ] && [ "$state" != Z ]
}
stop_all() {
  local pid
  for pid in "${pids[@]}"; do kill -TERM "$pid" 2>/dev/null; done
  for pid in "${pids[@]}"; do
    for _ in $(seq 50); do runs "$pid" || break; sleep 0.1; done
    kill -KILL "$pid" 2>/dev/null
  done
  wait 2>/dev/null
}
trap 'stop_all; exit 130' INT
trap 'stop_all; exit 143' TERM

for ((start = 0; start < ${#all_ids[@]}; start += per_process)); do
  chunk=("${all_ids[@]:start:per_process}")
  list=$(IFS=,; echo "${chunk[*]}")
  cmd=(agent --ros-args -p "robot_ids:=[$list]" "${agent_args[@]}")
  if [ -n "$run_dir" ]; then
    "${cmd[@]}" > "$run_dir/agents_${chunk[0]}.log" 2>&1 &
  else
    "${cmd[@]}" &
  fi
  pids+=($!)
  [ -n "$run_dir" ] && echo "$! $list" >> "$run_dir/agent_pids"
done
echo "[spawn_agents] ${#all_ids[@]} robots in ${#pids[@]} processes" >&2

status=0
left=${#pids[@]}
while [ "$left" -gt 0 ]; do
  wait -n
  code=$?
  left=$((left - 1))
  if [ "$code" -eq 2 ]; then
    echo "[spawn_agents] an agent exited with 2 (bad parameters): stopping the others" >&2
    stop_all
    exit 2
  elif [ "$code" -ne 0 ]; then
    echo "[spawn_agents] an agent exited with $code; the others go on" >&2
    status=$code
  fi
done
exit "$status"
