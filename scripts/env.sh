# Source this file (bash): sets the workspace up if needed, then puts ROS 2, the venv
# and the built workspace on the environment, isolated to this machine.
# Used by scripts/test.sh and scripts/demo.sh; handy in a shell too:
#   source scripts/env.sh && ros2 run ... (system ROS) or python -m ...
_pamplate_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
"$_pamplate_root/scripts/setup.sh" || return 1 2>/dev/null || exit 1
set +u
if [[ -f /opt/ros/jazzy/setup.bash && ${PAMPLATE_ROS:-auto} != wheels ]]; then
  source /opt/ros/jazzy/setup.bash
fi
source "$_pamplate_root/.venv/bin/activate"
source "$_pamplate_root/install/setup.bash"
if [[ ! -f /opt/ros/jazzy/setup.bash || ${PAMPLATE_ROS:-auto} == wheels ]]; then
  # The wheels install their ROS packages (std_msgs, rcl_interfaces, ...) into the venv,
  # laid out as a ROS prefix: put it on the ament index so that ROS tools find them.
  case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$VIRTUAL_ENV" ;;
  esac
fi
# Keep DDS discovery on loopback unless the user widens it (a rig spread over two
# machines needs SUBNET), and give this shell a domain of its own.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 100 + 1 ))}"
export PAMPLATE_ROOT="$_pamplate_root"
unset _pamplate_root
