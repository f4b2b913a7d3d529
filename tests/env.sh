# Source this (bash) before running anything that imports our interface packages with
# the test venv's rclpy:   . tests/env.sh
# It puts <repo>/build/ros_install (built by tests/setup_env.sh) on the Python and
# library paths. The wheels' own libraries need nothing: the ros-wheels-bootstrapper
# in the venv re-executes Python with them on LD_LIBRARY_PATH (keeping ours).
# Exports AGENT_DRIVER_REPO, AGENT_DRIVER_VENV, AGENT_DRIVER_PYTHON, AGENT_DRIVER_ROS_PREFIX.
# Safe to source more than once.
AGENT_DRIVER_REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
AGENT_DRIVER_VENV="$AGENT_DRIVER_REPO/.venv"
AGENT_DRIVER_PYTHON="$AGENT_DRIVER_VENV/bin/python3"
AGENT_DRIVER_ROS_PREFIX="$AGENT_DRIVER_REPO/build/ros_install"
export AGENT_DRIVER_REPO AGENT_DRIVER_VENV AGENT_DRIVER_PYTHON AGENT_DRIVER_ROS_PREFIX

if [ ! -f "$AGENT_DRIVER_ROS_PREFIX/.agent_driver_build.stamp" ]; then
  echo "tests/env.sh: $AGENT_DRIVER_ROS_PREFIX is not built; run tests/setup_env.sh" >&2
fi

# Prepend $2 to the colon list named $1 unless it is already there.
_agent_driver_prepend() {
  local cur="${!1:-}"
  case ":$cur:" in
    *":$2:"*) ;;
    *) export "$1=$2${cur:+:$cur}" ;;
  esac
}
_agent_driver_prepend PYTHONPATH "$AGENT_DRIVER_ROS_PREFIX/lib/python3.11/site-packages"
# The generated Python extensions link against lib<pkg>__rosidl_*.so in this prefix.
_agent_driver_prepend LD_LIBRARY_PATH "$AGENT_DRIVER_ROS_PREFIX/lib"
# Not needed by rclpy itself, but ament_index / rosidl_runtime_py lookups (type names
# -> packages) search it; venv last so our packages come first.
_agent_driver_prepend AMENT_PREFIX_PATH "$AGENT_DRIVER_VENV"
_agent_driver_prepend AMENT_PREFIX_PATH "$AGENT_DRIVER_ROS_PREFIX"
unset -f _agent_driver_prepend
