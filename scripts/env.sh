# shellcheck shell=bash
# Environment for running afm_ros from this checkout, with ROS 2 from the PyPI wheels in
# .venv (no system ROS needed). Source it, from bash, after scripts/setup.sh:
#
#   source scripts/env.sh
#   ros2-style:  install/afm_ros/lib/afm_ros/plant_node --ros-args --params-file ...
#
# Sets: AMENT_PREFIX_PATH (install/afm_ros for this package, .venv for the ROS packages of
# the wheels, which install share/ament_index there; .venv/opt/tf2_msgs, setup.sh's build of
# tf2_msgs), PYTHONPATH (repo root first; .venv/opt/tf2_msgs), PATH
# (.venv/bin), RMW_IMPLEMENTATION=rmw_fastrtps_cpp. Sources install/setup.bash (colcon's,
# which needs no ROS install) when it exists. Safe to source twice: entries are not
# duplicated.

_afm_repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

# _afm_prepend VAR DIR: put DIR first in the colon-separated VAR, once.
_afm_prepend() {
  local var="$1" dir="$2" old rest=''
  old="${!var:-}"
  local IFS=':'
  local entry
  for entry in $old; do
    [ -n "$entry" ] && [ "$entry" != "$dir" ] && rest="${rest:+$rest:}$entry"
  done
  export "$var=$dir${rest:+:$rest}"
}

if [ -f "$_afm_repo/install/setup.bash" ]; then
  # colcon's scripts read unset variables; do not let a caller's `set -u` trip on them.
  case $- in *u*) _afm_nounset=1; set +u ;; *) _afm_nounset=0 ;; esac
  # shellcheck disable=SC1091
  source "$_afm_repo/install/setup.bash"
  if [ "$_afm_nounset" = 1 ]; then set -u; fi
  unset _afm_nounset
fi

_afm_prepend AMENT_PREFIX_PATH "$_afm_repo/.venv"
# tf2_msgs, built by setup.sh where the environment lacks it (the PyPI wheels do).
if [ -d "$_afm_repo/.venv/opt/tf2_msgs/tf2_msgs" ]; then
  _afm_prepend AMENT_PREFIX_PATH "$_afm_repo/.venv/opt/tf2_msgs"
  _afm_prepend PYTHONPATH "$_afm_repo/.venv/opt/tf2_msgs"
fi
_afm_prepend AMENT_PREFIX_PATH "$_afm_repo/install/afm_ros"
_afm_prepend PYTHONPATH "$_afm_repo"
_afm_prepend PATH "$_afm_repo/.venv/bin"
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp

unset -f _afm_prepend
unset _afm_repo
