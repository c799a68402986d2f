#!/usr/bin/env bash
# Run one episode through the ROS runtime: grid_sim plus one agent node per robot.
#
#   run_episode.sh (--preset P [--seed S] [--case-index K] | --map M --scen S [--agents N])
#                  [--variant gat_gs] [--model PATH|untrained] [--per-process K|auto]
#                  [--shield idle|pibt] [--arbitration central|negotiated]
#                  [--preferences sorted|sampled] [--temperature T]
#                  [--distance-weight W]
#                  [--deadline SEC] [--horizon STEPS] [--step-period SEC]
#                  [--run-dir DIR] [--result FILE] [--timeout SEC] [--json]
#                  [--fleet-key FILE] [--lifelong [--tasks FILE | --task-seed S]] [--serve]
#                  [--sim-param KEY:=VALUE]... [--agent-param KEY:=VALUE]...
#                  [--sim-netns NS] [--agent-netns NS[,NS...]]
#
# Uses ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless set, and unless ROS_DOMAIN_ID is
# set a free domain id: one of 1..100 that no other run_episode.sh holds (a lock file
# per id under $GATGS_LOCK_DIR, default ${TMPDIR:-/tmp}/gatgs_ros_domains, held until
# the last process of the run has exited).  The episode gets a fresh random id that
# grid_sim and every agent are given, so the agents bind to this episode only; a
# second grid_sim on the same domain is reported, and the later one exits 2.
# --fleet-key FILE: the fleet's shared key (>= 16 bytes, e.g. from
# `head -c 32 /dev/urandom | base64 > FILE`): every message is then signed and
# unsigned ones rejected (see the README).  Without --model it uses the shipped model of the variant
# (models/<variant>.pt); when none is shipped it says so and runs an untrained model.
# --variant pibt: the non-learned baseline (goal-distance orders under PIBT, no model).
# --per-process: robots per agent process; auto (default) = one process per CPU
# core, which measured fastest at every size (the robots of a process think and
# decide in batches; one process per robot costs ~300 MB each and loses to context
# switches; see the README).
# --arbitration negotiated: no central planner, the robots negotiate PIBT among
# themselves and grid_sim only applies and checks their moves (docs/negotiation.md;
# default: config/sim.yaml's, central).
# --shield: grid_sim's shield (default: config/sim.yaml's, pibt); --preferences,
# --temperature and --distance-weight: how the agents turn logits into orders
# (default: config/sim.yaml's).
# --horizon STEPS (or --time-limit STEPS): the episode runs at most STEPS steps and
# grid_sim solves no expert for its limit (default 0: 3 x the expert's makespan, the
# solve bounded by grid_sim's expert_time_limit_s, else the lower-bound rule).
# --lifelong (needs --horizon): a robot that reaches its goal takes its next one, from
# the task file --tasks FILE (JSON {"goals": [[[row, col], ...], ...]}) or the seeded
# stream of --task-seed S (default 0); the summary gives the goals reached a step.
# --serve: the robots wait for goals sent over /robot_<i>/navigate (gatgs_msgs/action/
# Navigate, e.g. `ros2 action send_goal /robot_3/navigate gatgs_msgs/action/Navigate
# "{row: 4, col: 7}" --feedback`, or gatgs_ros.fleet.FleetClient) until Ctrl-C (or
# --horizon steps).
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
need() { [ $# -ge 2 ] || die "$1 needs a value (--help lists the options)"; }

here=$(cd "$(dirname "$0")" && pwd)
preset="" seed=0 case_index=0 map="" scen="" agents=0 variant=gat_gs model=""
per_process=auto deadline="" time_limit="" limit_flag="" step_period="" run_dir="" result=""
timeout=0 json=0 sim_netns="" agent_netns="" shield="" preferences="" temperature="" distance_weight=""
arbitration=""
fleet_key="" lifelong=0 tasks="" task_seed="" serve=0
sim_args=() agent_args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --preset) need "$@"; preset=$2; shift 2 ;;
    --seed) need "$@"; seed=$2; shift 2 ;;
    --case-index) need "$@"; case_index=$2; shift 2 ;;
    --map) need "$@"; map=$2; shift 2 ;;
    --scen) need "$@"; scen=$2; shift 2 ;;
    --agents) need "$@"; agents=$2; shift 2 ;;
    --variant) need "$@"; variant=$2; shift 2 ;;
    --model) need "$@"; model=$2; shift 2 ;;
    --per-process) need "$@"; per_process=$2; shift 2 ;;
    --shield) need "$@"; shield=$2; shift 2 ;;
    --arbitration) need "$@"; arbitration=$2; shift 2 ;;
    --preferences) need "$@"; preferences=$2; shift 2 ;;
    --temperature) need "$@"; temperature=$2; shift 2 ;;
    --distance-weight) need "$@"; distance_weight=$2; shift 2 ;;
    --deadline) need "$@"; deadline=$2; shift 2 ;;
    --horizon|--time-limit) need "$@"; time_limit=$2; limit_flag=$1; shift 2 ;;
    --step-period) need "$@"; step_period=$2; shift 2 ;;
    --run-dir) need "$@"; run_dir=$2; shift 2 ;;
    --result) need "$@"; result=$2; shift 2 ;;
    --timeout) need "$@"; timeout=$2; shift 2 ;;
    --json) json=1; shift ;;
    --fleet-key) need "$@"; fleet_key=$2; shift 2 ;;
    --lifelong) lifelong=1; shift ;;
    --serve) serve=1; shift ;;
    --tasks) need "$@"; tasks=$2; shift 2 ;;
    --task-seed) need "$@"; task_seed=$2; shift 2 ;;
    --sim-param) need "$@"; sim_args+=(-p "$2"); shift 2 ;;
    --agent-param) need "$@"; agent_args+=(-p "$2"); shift 2 ;;
    --sim-netns) need "$@"; sim_netns=$2; shift 2 ;;
    --agent-netns) need "$@"; agent_netns=$2; shift 2 ;;
    -h|--help) usage ;;
    *) die "unknown option $1 (--help lists them)" ;;
  esac
done

# Refuse bad input here, before anything starts.
[[ $agents =~ ^[0-9]+$ ]] || die "--agents must be an integer >= 0 (0 = all), not '$agents'"
[[ $seed =~ ^[0-9]+$ ]] || die "--seed must be an integer >= 0, not '$seed'"
[[ $case_index =~ ^[0-9]+$ ]] || die "--case-index must be an integer >= 0, not '$case_index'"
[[ $timeout =~ ^[0-9]+$ ]] || die "--timeout must be a whole number of seconds >= 0 (0 = none), not '$timeout'"
[ -z "$deadline" ] || { [[ $deadline =~ ^([0-9]+\.?[0-9]*|\.[0-9]+)$ ]] && [[ $deadline =~ [1-9] ]]; } \
  || die "--deadline must be a number of seconds > 0, not '$deadline'"
[ -z "$time_limit" ] || [[ $time_limit =~ ^(0|[1-9][0-9]*)$ ]] \
  || die "$limit_flag must be an integer >= 0 (0 = the rule), not '$time_limit'"
if [ "$lifelong" -eq 1 ]; then
  [ -n "$time_limit" ] && [ "$time_limit" != 0 ] \
    || die "--lifelong needs --horizon STEPS > 0 (a lifelong episode has no end)"
else
  [ -z "$tasks" ] && [ -z "$task_seed" ] \
    || die "$([ -n "$tasks" ] && echo --tasks || echo --task-seed) needs --lifelong"
fi
[ -z "$tasks" ] || [ -z "$task_seed" ] || die "--tasks and --task-seed exclude each other"
[ "$serve" -eq 0 ] || [ "$lifelong" -eq 0 ] || die "--serve and --lifelong exclude each other"
[ -z "$task_seed" ] || [[ $task_seed =~ ^[0-9]+$ ]] \
  || die "--task-seed must be an integer >= 0, not '$task_seed'"
if [ -n "$tasks" ]; then
  [ -f "$tasks" ] && [ -r "$tasks" ] || die "cannot read the task file $tasks"
  tasks=$(realpath "$tasks")
fi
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
if [ -n "$fleet_key" ]; then
  [ -f "$fleet_key" ] && [ -r "$fleet_key" ] || die "cannot read the fleet key file $fleet_key"
  [ "$(tr -d ' \t\n\r' < "$fleet_key" | wc -c)" -ge 16 ] \
    || die "the fleet key file $fleet_key holds fewer than 16 bytes"
  fleet_key=$(realpath "$fleet_key")
fi

if ! command -v grid_sim >/dev/null 2>&1; then
  # shellcheck source=env.sh
  source "$here/env.sh"
fi
command -v grid_sim >/dev/null 2>&1 || die "grid_sim not found: run make setup"
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
if [ -z "${ROS_DOMAIN_ID:-}" ]; then
  # A free domain: the first id from a random start whose lock no other run holds.
  # The lock's descriptor is inherited by every process started below, so the id
  # stays taken until the last of them has exited, even if this script is killed.
  lock_dir=${GATGS_LOCK_DIR:-${TMPDIR:-/tmp}/gatgs_ros_domains}
  mkdir -p "$lock_dir" 2>/dev/null && chmod 1777 "$lock_dir" 2>/dev/null
  first=$(( $(od -An -N2 -tu2 /dev/urandom) % 100 ))
  for ((k = 0; k < 100; k++)); do
    id=$(( (first + k) % 100 + 1 ))
    lock=$lock_dir/domain_$id.lock
    [ -e "$lock" ] || { : > "$lock" && chmod 666 "$lock"; } 2>/dev/null
    { exec {domain_fd}< "$lock"; } 2>/dev/null || continue
    if flock -n "$domain_fd"; then export ROS_DOMAIN_ID=$id; break; fi
    exec {domain_fd}<&-
  done
  [ -n "${ROS_DOMAIN_ID:-}" ] || die "no free ROS domain id in 1..100 (locks in $lock_dir)"
fi
# Quoted where it is passed ('...': a YAML string), or an id of decimal digits only
# (one run in about 2,000) would reach the nodes as an integer and be refused.
episode_id=$(od -An -N8 -tx1 /dev/urandom | tr -d ' \n')

# The case, in the parameter names both nodes share.
if [ -n "$preset" ]; then
  [ -z "$map$scen" ] || die "give --preset or --map/--scen, not both"
  case_args=(-p "preset:=$preset" -p "seed:=$seed" -p "case_index:=$case_index")
  n=$(python -c 'import sys; from gatgs_ros.presets import get_preset as g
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
  procs=$(nproc)
  per_process=$(( (n + procs - 1) / procs ))
fi

if [ "$variant" = pibt ]; then  # the baseline: goal-distance orders, no model
  [ -z "$model" ] || die "--variant pibt runs no model (drop --model)"
elif [ -z "$model" ]; then
  shipped=$(python -c '
import sys
from gatgs_ros.policy.checkpoint import shipped_model_path
from gatgs_ros.settings import load_variant
print(shipped_model_path(load_variant(sys.argv[1]).weights))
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

sim_params=("${case_args[@]}" -p "episode_id:='$episode_id'")
[ -n "$deadline" ] && sim_params+=(-p "step_deadline_s:=$deadline")
[ -n "$time_limit" ] && sim_params+=(-p "time_limit:=$time_limit")
[ -n "$step_period" ] && sim_params+=(-p "step_period_s:=$step_period")
[ -n "$shield" ] && sim_params+=(-p "shield:=$shield")
[ -n "$arbitration" ] && sim_params+=(-p "arbitration:=$arbitration")
[ "$lifelong" -eq 1 ] && sim_params+=(-p "lifelong:=true")
[ "$serve" -eq 1 ] && sim_params+=(-p "serve:=true")
[ -n "$tasks" ] && sim_params+=(-p "tasks_file:=$tasks")
[ -n "$task_seed" ] && sim_params+=(-p "task_seed:=$task_seed")
agent_params=("${case_args[@]}" -p "variant:=$variant" -p "episode_id:='$episode_id'")
[ -n "$model" ] && agent_params+=(-p "model:=$model")  # none for pibt: the agent's "" holds
if [ -n "$fleet_key" ]; then
  sim_params+=(-p "fleet_key_file:=$fleet_key")
  agent_params+=(-p "fleet_key_file:=$fleet_key")
fi
[ -n "$preferences" ] && agent_params+=(-p "preferences:=$preferences")
[ -n "$temperature" ] && agent_params+=(-p "temperature:=$temperature")
[ -n "$distance_weight" ] && agent_params+=(-p "distance_weight:=$distance_weight")

# The namespaces must exist (and this needs root) before anything starts.
IFS=, read -r -a hosts <<< "$agent_netns"
for ns in "$sim_netns" "${hosts[@]}"; do
  [ -z "$ns" ] || ip netns exec "$ns" true 2>/dev/null \
    || die "cannot enter network namespace $ns (it must exist, and this needs root)"
done

echo "run_episode.sh: $n robots, variant $variant, model ${model:-none}," \
     "shield ${shield:-of config/sim.yaml}${arbitration:+ ($arbitration)}," \
     "ROS_DOMAIN_ID=$ROS_DOMAIN_ID," \
     "episode $episode_id, fleet key ${fleet_key:-none}, logs in $run_dir" >&2
# The fleet itself: started, awaited, summarised and stopped by the project's launcher
# (gatgs_ros/ros/episode_runner.py); exec hands it the domain lock's descriptor.
run=(python -m gatgs_ros.ros.episode_runner --robots "$n" --per-process "$per_process"
     --run-dir "$run_dir" --result "$result" --timeout "$timeout"
     --sim-netns "$sim_netns" --agent-netns "$agent_netns")
[ "$json" -eq 1 ] && run+=(--json)
[ "$serve" -eq 1 ] && run+=(--serve)
for word in "${sim_params[@]}" "${sim_args[@]}"; do run+=("--sim-arg=$word"); done
for word in "${agent_params[@]}" "${agent_args[@]}"; do run+=("--agent-arg=$word"); done
exec "${run[@]}"
