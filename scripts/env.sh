# Environment for running exca_funnel_control from the checkout. Source it:
#
#   source scripts/env.sh       (bash or zsh; after scripts/bootstrap.sh)
#
# Activates <repo>/.venv and isolates ROS 2: DDS discovery stays on loopback,
# each shell gets its own domain and log folder, so parallel runs on one
# machine do not see each other's nodes.

if [ -n "${BASH_VERSION:-}" ]; then
    _exca_here="${BASH_SOURCE[0]}"
elif [ -n "${ZSH_VERSION:-}" ]; then
    # shellcheck disable=SC2296  # zsh-only expansion: path of the sourced file
    _exca_here="${(%):-%x}"
else
    _exca_here="$0"
fi
_exca_root="$(cd "$(dirname "$_exca_here")/.." && pwd)"

if [ ! -f "$_exca_root/.venv/bin/activate" ]; then
    echo "env.sh: $_exca_root/.venv is missing; run: bash $_exca_root/scripts/bootstrap.sh" >&2
    unset _exca_here _exca_root
    return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
. "$_exca_root/.venv/bin/activate"

export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# The only RMW the venv has (rclpy needs one).
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
# 1..101 from the PID (0 is everybody's default domain), unless chosen already.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 101 + 1 ))}"
ROS_LOG_DIR="$(mktemp -d "${TMPDIR:-/tmp}/exca_ros_log.XXXXXX")"
export ROS_LOG_DIR
# The editable install (scripts/bootstrap.sh) puts the executables where colcon does,
# in lib/exca_funnel_control (setup.cfg's [develop] script_dir): put them on PATH.
case ":$PATH:" in
    *":$VIRTUAL_ENV/lib/exca_funnel_control:"*) ;;
    *) export PATH="$VIRTUAL_ENV/lib/exca_funnel_control:$PATH" ;;
esac
# The ROS wheels install their share/ (ament index, message definitions)
# under the venv.
case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
# No PYTHONWARNINGS entry for lark's DeprecationWarning: Python hides
# DeprecationWarning outside __main__ by default, and pytest.ini filters it
# for the test run.

unset _exca_here _exca_root
