#!/usr/bin/env bash
# Make .venv a ROS 2 Jazzy prefix holding gatgs_msgs and gatgs_ros, from nothing.
#
# Steps, each skipped when its inputs are unchanged (stamps in .venv/.gatgs-stamps):
#   1. system tools (cmake, a C++ compiler, python3-venv) from Debian when missing;
#   2. the venv and every pinned package from requirements.lock;
#   3. the wheels' baked-in include paths rewritten (tools/fix_ros_wheel_paths.py);
#   4. colcon builds msg_defs/ (gatgs_msgs) and the root (gatgs_ros) into the venv
#      with --merge-install, so lib/gatgs_ros/<exe> and the ament index are there.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
venv=${GATGS_VENV:-$root/.venv}
python=${PYTHON:-python3}
stamps=$venv/.gatgs-stamps
cd "$root"

say() { echo "[bootstrap] $*"; }

hash_of() {  # one hash over the files under the given paths (missing paths count as empty)
  local paths=() p
  for p in "$@"; do [ -e "$p" ] && paths+=("$p"); done
  find "${paths[@]}" -type f ! -name '*.pyc' -print0 | sort -z | xargs -0 -r sha256sum \
    | sha256sum | cut -d' ' -f1
}

fresh() {  # fresh NAME HASH: true when step NAME already ran on these inputs
  [ -f "$stamps/$1" ] && [ "$(cat "$stamps/$1")" = "$2" ]
}

need_system_tools() {
  local missing=()
  command -v cmake >/dev/null || missing+=(cmake)
  command -v g++ >/dev/null || missing+=(g++)
  "$python" -c 'import ensurepip, venv' 2>/dev/null || missing+=(python3-venv)
  [ -f "$("$python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')/Python.h" ] \
    || missing+=(python3-dev)
  # ip (iproute2) for the multi-host tests, which only run as root.
  if [ "$(id -u)" = 0 ] && ! command -v ip >/dev/null; then missing+=(iproute2); fi
  # nftables for netns_fleet.sh --loss (packet loss inside its own namespaces), root only.
  if [ "$(id -u)" = 0 ] && ! command -v nft >/dev/null; then missing+=(nftables); fi
  if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" != 0 ]; then
      echo "[bootstrap] error: missing ${missing[*]}; install them (apt-get install ${missing[*]})" >&2
      exit 2
    fi
    say "installing ${missing[*]} from Debian"
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
  fi
}

if [ ! -x "$venv/bin/python" ]; then
  need_system_tools
  say "creating $venv"
  "$python" -m venv "$venv"
fi
mkdir -p "$stamps"

lock_hash=$(hash_of requirements.lock tools/fix_ros_wheel_paths.py)
if ! fresh pip "$lock_hash"; then
  need_system_tools
  say "installing pinned packages (requirements.lock)"
  "$venv/bin/pip" install -q --disable-pip-version-check 'pip==26.3' 'setuptools<80'
  "$venv/bin/pip" install -q --disable-pip-version-check -r requirements.lock
  "$venv/bin/python" tools/fix_ros_wheel_paths.py "$venv"
  echo "$lock_hash" > "$stamps/pip"
  rm -f "$stamps/msgs" "$stamps/pkg"
fi

export AMENT_PREFIX_PATH="$venv" CMAKE_PREFIX_PATH="$venv"
colcon_build() {
  # colcon stops crawling at a package, and the root is one: name both base paths.
  "$venv/bin/colcon" --log-base "$root/log" build --merge-install --install-base "$venv" \
    --build-base "$root/build" --packages-select "$@" --base-paths "$root" "$root/msg_defs"
}

msgs_hash=$(hash_of msg_defs)
if ! fresh msgs "$msgs_hash"; then
  say "building gatgs_msgs (msg_defs/)"
  colcon_build gatgs_msgs
  echo "$msgs_hash" > "$stamps/msgs"
fi

pkg_hash=$(hash_of setup.py setup.cfg package.xml resource gatgs_ros config models scripts)
if ! fresh pkg "$pkg_hash" || [ ! -x "$venv/lib/gatgs_ros/agent" ]; then
  say "building gatgs_ros"
  colcon_build gatgs_ros
  ln -sf ../lib/gatgs_ros/gatgs "$venv/bin/gatgs"
  echo "$pkg_hash" > "$stamps/pkg"
fi
say "ready: source scripts/env.sh to use $venv as a ROS 2 prefix"
