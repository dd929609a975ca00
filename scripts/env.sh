# Source this file (bash or zsh):  . scripts/env.sh
#
# Activates the cube_sorter venv, sources the colcon workspace in install/, and sets:
#   ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST   mandatory: keeps DDS discovery on loopback
#   RMW_IMPLEMENTATION=rmw_fastrtps_cpp       the RMW the PyPI wheels ship
#   ROS_DOMAIN_ID                             kept when set, else CUBE_SORTER_DOMAIN_ID or 42
#   FASTRTPS_DEFAULT_PROFILES_FILE            config/dds/fastdds.xml (Fast DDS timing), unless already set
#   MUJOCO_GL=egl                             headless MuJoCo rendering, unless already set
#   CUBE_SORTER_ROOT, CUBE_SORTER_CONFIG      the checkout and its config/ folder
# It changes nothing on disk; run scripts/setup.sh first (scripts/test.sh and sort_cubes.sh do).

if [ -n "${BASH_SOURCE:-}" ]; then
    _cs_here=${BASH_SOURCE[0]}
elif [ -n "${ZSH_VERSION:-}" ]; then
    # shellcheck disable=SC2296
    _cs_here=${(%):-%x}
else
    _cs_here=$0
fi
CUBE_SORTER_ROOT=$(cd "$(dirname "$_cs_here")/.." && pwd)
unset _cs_here
export CUBE_SORTER_ROOT
export CUBE_SORTER_CONFIG="$CUBE_SORTER_ROOT/config"

# DDS must never leave this machine: set before anything can start rclpy.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
unset ROS_LOCALHOST_ONLY 2>/dev/null || true
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-${CUBE_SORTER_DOMAIN_ID:-42}}
# Fast DDS (2.14 reads this variable): reliable samples lost on the loopback resent within 0.1 s, not 3 s
export FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-$CUBE_SORTER_CONFIG/dds/fastdds.xml}
export MUJOCO_GL=${MUJOCO_GL:-egl}
if [ "$MUJOCO_GL" = egl ]; then export PYOPENGL_PLATFORM=${PYOPENGL_PLATFORM:-egl}; fi
export PYTHONUNBUFFERED=1

if [ ! -f "$CUBE_SORTER_ROOT/.venv/bin/activate" ]; then
    echo "env.sh: no venv in $CUBE_SORTER_ROOT/.venv; run scripts/setup.sh first" >&2
    return 1 2>/dev/null || exit 1
fi
# shellcheck disable=SC1091
VIRTUAL_ENV_DISABLE_PROMPT=${VIRTUAL_ENV_DISABLE_PROMPT:-1} . "$CUBE_SORTER_ROOT/.venv/bin/activate"

# The wheels install ROS into the venv: it is the underlay.
case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
case ":${CMAKE_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}" ;;
esac

if [ -f "$CUBE_SORTER_ROOT/install/setup.sh" ]; then
    # colcon's POSIX setup.sh needs to be told where it lives when sourced.
    _cs_nounset=0
    case $- in *u*) _cs_nounset=1; set +u ;; esac
    COLCON_CURRENT_PREFIX="$CUBE_SORTER_ROOT/install" . "$CUBE_SORTER_ROOT/install/setup.sh"
    [ "$_cs_nounset" = 1 ] && set -u
    unset _cs_nounset
else
    echo "env.sh: the workspace is not built ($CUBE_SORTER_ROOT/install missing); run scripts/setup.sh" >&2
fi
