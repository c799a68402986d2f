# Source me: puts the project's venv on PATH and makes it the ROS 2 prefix.
# shellcheck shell=bash
_gatgs_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
_gatgs_venv=${GATGS_VENV:-$_gatgs_root/.venv}
export VIRTUAL_ENV="$_gatgs_venv"
export PATH="$_gatgs_venv/bin:$_gatgs_venv/lib/gatgs_ros:$PATH"
export AMENT_PREFIX_PATH="$_gatgs_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
export LD_LIBRARY_PATH="$_gatgs_venv/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
unset _gatgs_root _gatgs_venv
