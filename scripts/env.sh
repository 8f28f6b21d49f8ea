# Source this file (bash or zsh) to use the vibrobot_ros venv from a shell:
#     source scripts/env.sh
# It puts .venv/bin first on PATH, points the ament index and CMake at the venv prefix
# and keeps ROS 2 discovery on this machine.  Safe to source more than once and under
# `set -u`.  It does not activate the venv's prompt; `.venv/bin/python` works without it.

if [ -n "${BASH_SOURCE:-}" ]; then
    _vibrobot_env_file="${BASH_SOURCE[0]}"
elif [ -n "${ZSH_VERSION:-}" ]; then
    eval '_vibrobot_env_file="${(%):-%x}"'
else
    _vibrobot_env_file="$0"
fi
VIBROBOT_ROOT="$(cd "$(dirname "$_vibrobot_env_file")/.." && pwd)"
VIBROBOT_VENV="$VIBROBOT_ROOT/.venv"
export VIBROBOT_ROOT VIBROBOT_VENV
unset _vibrobot_env_file

_vibrobot_prepend() {  # VAR DIR: put DIR first in the colon list VAR, once
    local _cur
    eval "_cur=\"\${$1:-}\""
    case ":$_cur:" in
        *":$2:"*) ;;
        *) eval "export $1=\"$2\${_cur:+:\$_cur}\"" ;;
    esac
}
_vibrobot_prepend PATH "$VIBROBOT_VENV/bin"
_vibrobot_prepend AMENT_PREFIX_PATH "$VIBROBOT_VENV"
_vibrobot_prepend CMAKE_PREFIX_PATH "$VIBROBOT_VENV"
unset -f _vibrobot_prepend

# Discovery on localhost only: never send DDS traffic off this machine.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# The only rmw implementation that exists as a wheel.
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
# Let the venv's Python set its own LD_LIBRARY_PATH (ros_wheels_bootstrapper) even when
# this shell was started from another ROS-wheels venv.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE
