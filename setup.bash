# `source setup.bash` (from any directory, after `make setup`): a shell with the environment `make` uses.
#
# The venv (ROS 2 Jazzy from PyPI wheels, this package in editable mode, ros2cli), the venv's ament index
# (ros2 pkg / run / launch find coupled_ds_ros), DDS on loopback on our own domain, ROS logs and the numba
# cache inside the checkout. A variable you set before keeps its value (ROS_DOMAIN_ID=7 source setup.bash),
# as with the Makefile's `?=`; test/test_environment.py checks that both give the same values.
_coupled_ds_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)"
if [ ! -f "$_coupled_ds_root/.venv/bin/activate" ]; then
  echo "setup.bash: $_coupled_ds_root/.venv does not exist yet: run 'make setup' first" >&2
else
  if [ "${VIRTUAL_ENV:-}" != "$_coupled_ds_root/.venv" ]; then
    # shellcheck disable=SC1091
    source "$_coupled_ds_root/.venv/bin/activate"
  fi
  case ":${AMENT_PREFIX_PATH:-}:" in
    *":$_coupled_ds_root/.venv:"*) ;;
    *) export AMENT_PREFIX_PATH="$_coupled_ds_root/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
  esac
  export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
  export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
  export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
  export ROS_HOME="${ROS_HOME:-$_coupled_ds_root/.ros}"
  export ROS_LOG_DIR="${ROS_LOG_DIR:-$_coupled_ds_root/.ros/log}"
  export MPLBACKEND="${MPLBACKEND:-Agg}"
  export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$_coupled_ds_root/.cache/numba}"
fi
unset _coupled_ds_root
