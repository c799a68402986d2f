#!/usr/bin/env bash
# Run one episode through the ROS runtime: grid_sim plus one agent node per robot.
#
#   run_episode.sh (--preset P [--seed S] [--case-index K] | --map M --scen S [--agents N])
#                  [--variant gat_gs] [--model PATH|untrained] [--per-process K|auto]
#                  [--shield idle|pibt] [--preferences sorted|sampled] [--temperature T]
#                  [--distance-weight W]
#                  [--deadline SEC] [--time-limit STEPS] [--step-period SEC]
#                  [--run-dir DIR] [--result FILE] [--timeout SEC] [--json]
#                  [--sim-param KEY:=VALUE]... [--agent-param KEY:=VALUE]...
#                  [--sim-netns NS] [--agent-netns NS[,NS...]]
#
# Uses a fresh ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless they
# are set.  Without --model it uses the shipped model of the variant
# (models/<variant>.pt); when none is shipped it says so and runs an untrained model.
# --per-process: robots per agent process; auto (default) = about two processes per
# CPU core, which measured fastest (one process per robot costs ~250 MB each and
# loses to context switches beyond a few processes per core; see the README).
# --shield: grid_sim's shield (default: config/sim.yaml's, pibt); --preferences,
# --temperature and --distance-weight: how the agents turn logits into orders
# (default: config/sim.yaml's).
# Logs and the result JSON go to --run-dir (default: a temporary folder, kept).
# Prints a summary (--json: the whole result) and exits with grid_sim's code:
# 0 success, 1 failed episode, 2 bad input.  Every process it started is stopped on
# exit, Ctrl-C or SIGTERM.  --sim-param/--agent-param set any parameter of
# config/grid_sim.yaml / config/agent.yaml (repeat the option per parameter).
# --sim-netns/--agent-netns run grid_sim / the agents inside network namespaces
# (root; scripts/netns_fleet.sh makes them): the robots are split into contiguous
# blocks, one per agent namespace, whose logs go to DIR/<namespace>/.
set -uo pipefail

usage() { awk 'NR > 1 && !/^#/ { exit } NR > 1 { sub(/^# ?/, ""); print }' "$0"; exit 2; }
die() { echo "run_episode.sh: $*" >&2; exit 2; }

here=$(cd "$(dirname "$0")" && pwd)
preset="" seed=0 case_index=0 map="" scen="" agents=0 variant=gat_gs model=""
per_process=auto deadline="" time_limit="" step_period="" run_dir="" result=""
timeout=0 json=0 sim_netns="" agent_netns="" shield="" preferences="" temperature="" distance_weight=""
sim_args=() agent_args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --preset) preset=$2; shift 2 ;;
    --seed) seed=$2; shift 2 ;;
    --case-index) case_index=$2; shift 2 ;;
    --map) map=$2; shift 2 ;;
    --scen) scen=$2; shift 2 ;;
    --agents) agents=$2; shift 2 ;;
    --variant) variant=$2; shift 2 ;;
    --model) model=$2; shift 2 ;;
    --per-process) per_process=$2; shift 2 ;;
    --shield) shield=$2; shift 2 ;;
    --preferences) preferences=$2; shift 2 ;;
    --temperature) temperature=$2; shift 2 ;;
    --distance-weight) distance_weight=$2; shift 2 ;;
    --deadline) deadline=$2; shift 2 ;;
    --time-limit) time_limit=$2; shift 2 ;;
    --step-period) step_period=$2; shift 2 ;;
    --run-dir) run_dir=$2; shift 2 ;;
    --result) result=$2; shift 2 ;;
    --timeout) timeout=$2; shift 2 ;;
    --json) json=1; shift ;;
    --sim-param) sim_args+=(-p "$2"); shift 2 ;;
    --agent-param) agent_args+=(-p "$2"); shift 2 ;;
    --sim-netns) sim_netns=$2; shift 2 ;;
    --agent-netns) agent_netns=$2; shift 2 ;;
    -h|--help) usage ;;
    *) die "unknown option $1 (--help lists them)" ;;
  esac
done

# Refuse bad input here, before anything starts.
[[ $agents =~ ^[0-9]+$ ]] || die "--agents must be an integer >= 0 (0 = all), not '$agents'"
[ -z "$deadline" ] || { [[ $deadline =~ ^([0-9]+\.?[0-9]*|\.[0-9]+)$ ]] && [[ $deadline =~ [1-9] ]]; } \
  || die "--deadline must be a number of seconds > 0, not '$deadline'"
[ -z "$time_limit" ] || [[ $time_limit =~ ^(0|[1-9][0-9]*)$ ]] \
  || die "--time-limit must be an integer >= 0 (0 = the rule), not '$time_limit'"
[ "$per_process" = auto ] || [[ $per_process =~ ^[1-9][0-9]*$ ]] \
  || die "--per-process must be auto or an integer >= 1, not '$per_process'"
if [ -n "$result" ]; then
  result_dir=$(dirname "$result")
  mkdir -p "$result_dir" 2>/dev/null || die "cannot create the result's folder $result_dir"
  [ ! -d "$result" ] || die "--result is a folder, not a file: $result"
  probe=$(mktemp "$result_dir/.run_episode.XXXXXX" 2>/dev/null) && rm -f "$probe" \
    || die "cannot write in the result's folder $result_dir"
fi
for f in "$map" "$scen"; do
  [ -z "$f" ] || [ ! -f "$f" ] || [ -r "$f" ] || die "cannot read $f (permission denied)"
done

if ! command -v grid_sim >/dev/null 2>&1; then
  # shellcheck source=env.sh
  source "$here/env.sh"
fi
command -v grid_sim >/dev/null 2>&1 || die "grid_sim not found: run make setup"
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 1 ))}
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}

# The case, in the parameter names both nodes share.
if [ -n "$preset" ]; then
  [ -z "$map$scen" ] || die "give --preset or --map/--scen, not both"
  case_args=(-p "preset:=$preset" -p "seed:=$seed" -p "case_index:=$case_index")
  n=$(python -c 'import sys; from gatgs_ros.core.cases import get_preset as g
print(g(sys.argv[1]).num_agents)' "$preset" 2>/dev/null) || die "unknown preset $preset"
else
  [ -n "$map" ] && [ -n "$scen" ] || die "no case: give --preset P or --map M --scen S"
  [ -f "$map" ] || die "map file not found: $map"
  [ -f "$scen" ] || die "scen file not found: $scen"
  map=$(realpath "$map") scen=$(realpath "$scen")
  case_args=(-p "map:=$map" -p "scen:=$scen" -p "agents:=$agents")
  n=$(python -c '
import sys
from gatgs_ros.core.movingai import load_case
try:
    print(load_case(sys.argv[1], sys.argv[2], int(sys.argv[3]) or None,
                    allow_overlap=True).num_agents)
except Exception as e:  # one line, not a traceback: the message names the file
    print(e)
    sys.exit(1)' "$map" "$scen" "$agents") || die "cannot read the case: $n"
fi

if [ "$per_process" = auto ]; then
  procs=$(( 2 * $(nproc) ))
  per_process=$(( (n + procs - 1) / procs ))
fi

if [ -z "$model" ]; then
  shipped=$(python -c '
import sys
from gatgs_ros.config import load_config, share_dir
from gatgs_ros.policy.variants import load_variant
print(share_dir() / load_config("policy")["eval"]["models_dir"]
      / (load_variant(sys.argv[1]).weights + ".pt"))
' "$variant" 2>/dev/null) || die "unknown variant $variant"
  if [ -f "$shipped" ]; then
    model=$shipped
  else
    echo "run_episode.sh: no trained model is shipped yet ($shipped missing):" \
         "running an UNTRAINED $variant model (random weights, seed 0)." >&2
    echo "run_episode.sh: expect robots to wander; the run only shows the runtime working." >&2
    model=untrained
  fi
fi

run_dir=${run_dir:-$(mktemp -d "${TMPDIR:-/tmp}/gatgs_episode.XXXXXX")}
mkdir -p "$run_dir" 2>/dev/null || die "cannot create the run folder $run_dir"
result=${result:-$run_dir/result.json}
rm -f "$result"

sim_params=("${case_args[@]}" -p "result_file:=$result")
[ -n "$deadline" ] && sim_params+=(-p "step_deadline_s:=$deadline")
[ -n "$time_limit" ] && sim_params+=(-p "time_limit:=$time_limit")
[ -n "$step_period" ] && sim_params+=(-p "step_period_s:=$step_period")
[ -n "$shield" ] && sim_params+=(-p "shield:=$shield")
agent_params=("${case_args[@]}" -p "variant:=$variant" -p "model:=$model")
[ -n "$preferences" ] && agent_params+=(-p "preferences:=$preferences")
[ -n "$temperature" ] && agent_params+=(-p "temperature:=$temperature")
[ -n "$distance_weight" ] && agent_params+=(-p "distance_weight:=$distance_weight")

# The agent namespaces ("" = this one) and a command prefix per namespace.
IFS=, read -r -a hosts <<< "$agent_netns"
[ ${#hosts[@]} -gt 0 ] || hosts=("")
for ns in "$sim_netns" "${hosts[@]}"; do
  [ -z "$ns" ] || ip netns exec "$ns" true 2>/dev/null \
    || die "cannot enter network namespace $ns (it must exist, and this needs root)"
done
in_ns() { if [ -n "$1" ]; then echo ip netns exec "$1"; fi; }

set -m  # every background job in its own process group, so cleanup reaches all
sim_pid="" spawn_pids=()
cleanup() {
  local pgid
  trap - EXIT INT TERM
  for pgid in "${spawn_pids[@]}" $sim_pid; do kill -TERM -- "-$pgid" 2>/dev/null; done
  for pgid in "${spawn_pids[@]}" $sim_pid; do
    for _ in $(seq 50); do kill -0 -- "-$pgid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL -- "-$pgid" 2>/dev/null
  done
  wait 2>/dev/null
}
trap cleanup EXIT
trap 'echo "run_episode.sh: interrupted" >&2; exit 130' INT
trap 'exit 143' TERM

echo "run_episode.sh: $n robots, variant $variant, model $model," \
     "shield ${shield:-of config/sim.yaml}, ROS_DOMAIN_ID=$ROS_DOMAIN_ID," \
     "logs in $run_dir" >&2
# shellcheck disable=SC2046  # in_ns prints a word list on purpose
$(in_ns "$sim_netns") grid_sim --ros-args "${sim_params[@]}" "${sim_args[@]}" \
  > "$run_dir/grid_sim.log" 2>&1 &
sim_pid=$!
k=${#hosts[@]}
for ((h = 0; h < k; h++)); do
  lo=$(( h * n / k )) hi=$(( (h + 1) * n / k ))
  [ "$hi" -gt "$lo" ] || continue
  dir=$run_dir${hosts[h]:+/${hosts[h]}}
  mkdir -p "$dir"
  [ -z "${hosts[h]}" ] || echo "run_episode.sh: robots $lo-$((hi - 1)) in ${hosts[h]}" >&2
  # shellcheck disable=SC2046
  $(in_ns "${hosts[h]}") bash "$here/spawn_agents.sh" "$((hi - lo))" \
    --ids "$(seq -s, "$lo" "$((hi - 1))")" --per-process "$per_process" --run-dir "$dir" \
    -- "${agent_params[@]}" "${agent_args[@]}" > "$dir/spawn.log" 2>&1 &
  spawn_pids+=($!)
done
echo "$sim_pid" > "$run_dir/grid_sim.pid"

began=$SECONDS
code=""
running=("${spawn_pids[@]}")
while [ -z "$code" ] && kill -0 "$sim_pid" 2>/dev/null; do
  still=()
  for pid in "${running[@]}"; do
    if kill -0 "$pid" 2>/dev/null; then still+=("$pid"); continue; fi
    wait "$pid"; agents_code=$?
    if [ "$agents_code" -eq 2 ]; then
      echo "run_episode.sh: an agent refused its parameters:" >&2
      grep -h -m1 -E "FATAL|Error|error" "$run_dir"/agents_*.log "$run_dir"/*/agents_*.log \
        >&2 2>/dev/null
      code=2
    fi
  done
  running=("${still[@]}")
  if [ -z "$code" ] && [ "$timeout" -gt 0 ] && [ $((SECONDS - began)) -ge "$timeout" ]; then
    echo "run_episode.sh: no result after $timeout s: giving up" >&2
    code=1
  fi
  [ -n "$code" ] || sleep 0.2
done
if [ -z "$code" ]; then
  wait "$sim_pid"; code=$?
fi
if [ "$code" -eq 2 ] && grep -q FATAL "$run_dir/grid_sim.log"; then
  grep -h -m1 FATAL "$run_dir/grid_sim.log" >&2
fi

if [ -f "$result" ]; then
  if [ "$json" -eq 1 ]; then
    cat "$result"
  else
    python - "$result" <<'EOF'
import json, sys
r = json.load(open(sys.argv[1]))
w = r["wall"]
print(f"{r['case']}: {'SUCCESS' if r['success'] else 'FAILED'} ({r['message']}),"
      f" shield {r['shield']['shield']}")
print(f"  robots {r['num_agents']}, steps {r['steps']} of {r['time_limit']}"
      f" ({r['time_limit_source']}), makespan {r['makespan']}, flowtime {r['flowtime']}"
      f" (expert {r['expert_flowtime']}), flowtime variation {r['flowtime_variation']}")
print(f"  communication frequency {r['comm_frequency']} feature transfers;"
      f" requests sent {r['requests']['sent']}, failed {r['requests']['failed']}"
      f" (timed out {r['requests']['timed_out']});"
      f" cross-check {'consistent' if r['cross_check']['consistent'] else 'MISMATCH'}")
print(f"  messages {r['messages_by_kind']}")
rej = {k: v for k, v in r['rejected']['by_reason'].items() if v}
print(f"  rejected {rej or 'none'}; lost robots {[x['robot'] for x in r['lost_robots']] or 'none'}")
if w["steps_per_s"]:
    print(f"  {w['steps_per_s']:.1f} steps/s, step median {1e3 * w['step_median_s']:.1f} ms,"
          f" p95 {1e3 * w['step_p95_s']:.1f} ms;"
          f" grid_sim setup {w['init_s']:.1f} s, robots connected {w['connect_s']:.1f} s later")
print(f"  result: {sys.argv[1]}")
EOF
  fi
else
  echo "run_episode.sh: no result (grid_sim exit $code); see $run_dir/grid_sim.log" >&2
fi
exit "$code"
