#!/usr/bin/env bash
# Run one episode with the robots on K separate "hosts": network namespaces on a bridge.
#
#   netns_fleet.sh [--hosts K] [--discovery multicast|static] [--subnet A.B.C]
#                  [--cut HOST:STEP:SECONDS]... [--loss P] [--run-dir DIR] [RUN_EPISODE_OPTIONS...]
#
# Root only.  Makes K+1 network namespaces of its own: a switch (a bridge) and K hosts,
# each joined to the bridge by a veth pair and given A.B.C.<1..K>/24 (default
# 10.77.0; the addresses exist only inside these namespaces).  grid_sim runs on host 0,
# the robots are split into contiguous blocks over hosts 1..K-1 (K = 1: everything on
# host 0), each host's agents in their own processes (--per-process, as run_episode.sh).
# DDS discovery (--discovery):
#   multicast (default)  ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, the ROS 2 default on a
#                        LAN: SPDP multicast over the bridge (a 224.0.0.0/4 route on
#                        each host's eth0).
#   static               ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST plus ROS_STATIC_PEERS
#                        listing every host: unicast only, for networks that drop
#                        multicast (Wi-Fi, VPNs, clouds).
# Fast DDS is held to UDPv4 (FASTDDS_BUILTIN_TRANSPORTS): its shared-memory transport
# would otherwise carry the traffic between the namespaces past the network.  Unless
# FASTRTPS_DEFAULT_PROFILES_FILE names another, config/fastdds.xml is its profile: a
# reliable writer announces its samples every 10 ms instead of every 3 s, so a lost
# one is sent again within a step (docs/multihost.md).
# --cut H:S:T takes host H's link down (on the switch side) once grid_sim has logged
# step S, for T seconds, then brings it back; repeatable.  The cuts are logged in
# DIR/cuts.log and printed.  --loss P drops P per cent (an integer 0..100) of the UDP
# datagrams each host sends or receives on its network link (nftables inside the
# hosts' namespaces only, `numgen random`; loopback inside a host is untouched); the
# datagrams dropped per host and direction go to DIR/loss.log and are printed.  Everything else goes to scripts/run_episode.sh (case,
# model, --shield, deadlines, --sim-param/--agent-param, --json ...).  Exits with its code.
# On exit, Ctrl-C or SIGTERM every process in the namespaces is stopped and the
# namespaces are deleted.
set -uo pipefail

usage() { sed -n '2,32p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
die() { echo "netns_fleet.sh: $*" >&2; exit 2; }

here=$(cd "$(dirname "$0")" && pwd)
hosts=3 discovery=multicast subnet=10.77.0 run_dir="" cuts=() pass=() loss=0
while [ $# -gt 0 ]; do
  case "$1" in
    --hosts) hosts=$2; shift 2 ;;
    --discovery) discovery=$2; shift 2 ;;
    --subnet) subnet=$2; shift 2 ;;
    --cut) cuts+=("$2"); shift 2 ;;
    --loss) [ $# -ge 2 ] || die "--loss needs a value"; loss=$2; shift 2 ;;
    --run-dir) run_dir=$2; shift 2 ;;
    -h|--help) usage ;;
    *) pass+=("$1"); shift ;;
  esac
done
[ "$(id -u)" -eq 0 ] || die "needs root (it creates network namespaces); run it as root"
command -v ip >/dev/null 2>&1 || die "the ip command (iproute2) is missing"
[[ "$hosts" =~ ^[0-9]+$ && "$hosts" -ge 1 && "$hosts" -le 200 ]] \
  || die "--hosts must be 1..200, got $hosts"
[[ "$subnet" =~ ^[0-9]+\.[0-9]+\.[0-9]+$ ]] || die "--subnet must look like 10.77.0"
case "$discovery" in multicast|static) ;; *) die "--discovery: multicast or static" ;; esac
[[ "$loss" =~ ^[0-9]+$ && "$loss" -le 100 ]] \
  || die "--loss must be a whole per cent 0..100, got $loss"
[ "$loss" -eq 0 ] || command -v nft >/dev/null 2>&1 \
  || die "--loss needs nftables (apt-get install nftables; tools/bootstrap.sh does it as root)"
for cut in "${cuts[@]}"; do
  [[ "$cut" =~ ^[0-9]+:[0-9]+:[0-9]+(\.[0-9]+)?$ ]] || die "--cut wants HOST:STEP:SECONDS, got $cut"
  [ "${cut%%:*}" -lt "$hosts" ] || die "--cut $cut: there is no host ${cut%%:*}"
done

tag=gatgs$$
sw=$tag-sw
ns_of() { echo "$tag-h$1"; }
run_dir=${run_dir:-$(mktemp -d "${TMPDIR:-/tmp}/gatgs_netns.XXXXXX")}
mkdir -p "$run_dir"

episode_pid="" watcher_pids=()
teardown() {
  local ns pid
  trap - EXIT INT TERM
  [ -z "$episode_pid" ] || kill -TERM "$episode_pid" 2>/dev/null
  [ -z "$episode_pid" ] || wait "$episode_pid" 2>/dev/null
  for pid in "${watcher_pids[@]}"; do kill -TERM "$pid" 2>/dev/null; done
  for ((h = 0; h < hosts; h++)); do
    ns=$(ns_of "$h")
    ip netns pids "$ns" 2>/dev/null | xargs -r kill -KILL 2>/dev/null
    ip netns del "$ns" 2>/dev/null
  done
  ip netns del "$sw" 2>/dev/null
  wait 2>/dev/null
}
trap teardown EXIT
trap 'echo "netns_fleet.sh: interrupted" >&2; exit 130' INT
trap 'exit 143' TERM

# The network: one bridge in the switch namespace, a veth pair per host.
ip netns add "$sw" || die "cannot create network namespaces (ip netns add failed)"
ip -n "$sw" link add br0 type bridge && ip -n "$sw" link set br0 up \
  && ip -n "$sw" link set lo up || die "cannot create the bridge"
peers=()
for ((h = 0; h < hosts; h++)); do
  ns=$(ns_of "$h")
  ip netns add "$ns" \
    && ip -n "$sw" link add "port$h" type veth peer name eth0 netns "$ns" \
    && ip -n "$sw" link set "port$h" master br0 up \
    && ip -n "$ns" addr add "$subnet.$((h + 1))/24" dev eth0 \
    && ip -n "$ns" link set eth0 up && ip -n "$ns" link set lo up \
    && ip -n "$ns" route add 224.0.0.0/4 dev eth0 \
    || die "cannot set up host $h"
  peers+=("$subnet.$((h + 1))")
  if [ "$loss" -gt 0 ]; then  # inside this host's namespace, on its link only
    ip netns exec "$ns" nft -f - <<EOF || die "cannot set up the packet loss of host $h"
table inet gatgs_loss {
  counter dropped_in {}
  counter dropped_out {}
  chain lossy_in {
    type filter hook input priority 0; policy accept;
    iifname "eth0" meta l4proto udp numgen random mod 100 < $loss counter name dropped_in drop
  }
  chain lossy_out {
    type filter hook output priority 0; policy accept;
    oifname "eth0" meta l4proto udp numgen random mod 100 < $loss counter name dropped_out drop
  }
}
EOF
  fi
done
lossy=""
[ "$loss" -eq 0 ] || lossy=", $loss% UDP loss on every host link"
echo "netns_fleet.sh: $hosts hosts ${peers[*]} on a bridge in $sw, discovery $discovery$lossy" >&2

export FASTDDS_BUILTIN_TRANSPORTS=UDPv4
export FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-$here/../config/fastdds.xml}
if [ "$discovery" = multicast ]; then
  export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
  unset ROS_STATIC_PEERS
else
  export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
  ROS_STATIC_PEERS=$(IFS=';'; echo "${peers[*]}")
  export ROS_STATIC_PEERS
fi

agent_hosts=()
for ((h = (hosts > 1 ? 1 : 0); h < hosts; h++)); do agent_hosts+=("$(ns_of "$h")"); done
sim_params=()
[ ${#cuts[@]} -eq 0 ] || sim_params=(--sim-param log_progress_every:=1)

# The watchers read grid_sim's log: start them on a fresh one.
rm -f "$run_dir/grid_sim.log"
: > "$run_dir/cuts.log"
cut_link() {  # host step seconds: wait for the step, cut, wait, restore
  local log=$run_dir/grid_sim.log
  until grep -q "step $2:" "$log" 2>/dev/null; do sleep 0.05; done
  ip -n "$sw" link set "port$1" down
  echo "$(date +%s.%N) host $1 cut after step $2 for $3 s" | tee -a "$run_dir/cuts.log" >&2
  sleep "$3"
  ip -n "$sw" link set "port$1" up
  echo "$(date +%s.%N) host $1 restored" | tee -a "$run_dir/cuts.log" >&2
}
for cut in "${cuts[@]}"; do
  IFS=: read -r c_host c_step c_for <<< "$cut"
  cut_link "$c_host" "$c_step" "$c_for" &
  watcher_pids+=($!)
done

bash "$here/run_episode.sh" --run-dir "$run_dir" --sim-netns "$(ns_of 0)" \
  --agent-netns "$(IFS=,; echo "${agent_hosts[*]}")" "${sim_params[@]}" "${pass[@]}" &
episode_pid=$!
wait "$episode_pid"
code=$?
episode_pid=""
if [ "$loss" -gt 0 ]; then  # what the loss took, per host, before the namespaces go
  for ((h = 0; h < hosts; h++)); do
    counts=$(ip netns exec "$(ns_of "$h")" nft list counters table inet gatgs_loss 2>/dev/null \
      | awk '/counter dropped_/ { name = $2 } /packets/ { print name "=" $2 }' | tr '\n' ' ')
    echo "host $h: $counts" >> "$run_dir/loss.log"
  done
  echo "netns_fleet.sh: $loss% loss, datagrams dropped: $(tr '\n' ';' < "$run_dir/loss.log")" >&2
fi
exit "$code"
