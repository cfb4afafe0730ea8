# shellcheck shell=bash
# Put this shell into the affine_nh environment:   source scripts/env.sh   (from any directory)
#
# ROS 2 Jazzy (/opt/ros/jazzy when installed, otherwise the PyPI wheels in .venv/), the .venv/,
# then the colcon overlay ros2_ws/install. Safe to source repeatedly; never exits your shell.
# Sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, ROS_PYTHON_CHECK_FIELDS=1 (message field type
# and range checks) and FASTRTPS_DEFAULT_PROFILES_FILE=config/fastdds_profiles.xml (writer
# heartbeat 0.1 s) unless you set them yourself.
# Build the environment first with scripts/setup.sh.

_affine_nh_prepend() {  # _affine_nh_prepend VAR DIR: put DIR first in the :-list VAR unless it is there
    local var="$1" dir="$2" cur
    cur="${!var:-}"
    case ":$cur:" in
        *":$dir:"*) ;;                               # already present: leave the order alone
        *) export "$var=$dir${cur:+:$cur}" ;;
    esac
}

_affine_nh_env() {
    local repo venv ws ros_setup mode d
    repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)" || return 1
    venv="$repo/.venv"
    ws="$repo/ros2_ws"
    ros_setup="${AFFINE_NH_ROS_SETUP:-/opt/ros/jazzy/setup.bash}"
    export AFFINE_NH_ROOT="$repo"
    export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
    # Generated message classes check field types and ranges only with this set: without it a
    # uint8 of 300 is sent as 44 and a str in a float64 field aborts the process inside rosidl's C.
    export ROS_PYTHON_CHECK_FIELDS="${ROS_PYTHON_CHECK_FIELDS:-1}"
    # Fast DDS writer heartbeat 0.1 s instead of 3 s: a sample a reader missed is repaired in time
    # (config/fastdds_profiles.xml says why and what was measured).
    export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$repo/config/fastdds_profiles.xml}"

    if [ -f "$ros_setup" ] && [ "${AFFINE_NH_FORCE_VENV:-0}" != "1" ]; then
        mode=system
        # shellcheck disable=SC1090
        source "$ros_setup" || { echo "affine_nh env: sourcing $ros_setup failed" >&2; return 1; }
    else
        mode=venv
    fi

    if [ ! -x "$venv/bin/python" ]; then
        echo "affine_nh env: $venv does not exist yet; run $repo/scripts/setup.sh" >&2
        return 1
    fi
    # The venv (like bin/activate, but idempotent and without changing the prompt).
    export VIRTUAL_ENV="$venv"
    case ":$PATH:" in
        ":$venv/bin:"*) ;;                           # already first
        *) PATH="$venv/bin:$(printf '%s' ":$PATH:" | sed "s#:$venv/bin:#:#g; s#^:##; s#:\$##")"; export PATH ;;
    esac
    hash -r 2>/dev/null

    if [ "$mode" = venv ]; then
        _affine_nh_prepend AMENT_PREFIX_PATH "$venv"
        _affine_nh_prepend CMAKE_PREFIX_PATH "$venv"
        # What the wheels' ros_wheels_bootstrapper.pth would otherwise do by re-executing every
        # Python start: put the venv's lib/ and the wheels' bundled ros_*.libs on LD_LIBRARY_PATH.
        for d in "$venv"/lib/python3.*/site-packages/ros_*.libs; do
            [ -d "$d" ] && _affine_nh_prepend LD_LIBRARY_PATH "$d"
        done
        _affine_nh_prepend LD_LIBRARY_PATH "$venv/lib"
        export _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
    fi

    local overlay=""
    if [ -f "$ws/install/local_setup.bash" ]; then
        overlay="$ws/install/local_setup.bash"
    elif [ -f "$ws/install/setup.bash" ]; then
        overlay="$ws/install/setup.bash"
    fi
    if [ -z "$overlay" ]; then
        echo "affine_nh env: the workspace is not built ($ws/install/local_setup.bash missing); run $repo/scripts/setup.sh" >&2
        return 1
    fi
    # shellcheck disable=SC1090
    source "$overlay" || { echo "affine_nh env: sourcing $overlay failed" >&2; return 1; }
    return 0
}

# Run with the caller's errexit/nounset switched off (ROS setup files are not nounset-safe),
# then restore them, so that neither a failure here nor `set -e` leaks into the user's shell.
_affine_nh_opts="$-"
set +eu
_affine_nh_env
_affine_nh_rc=$?
case "$_affine_nh_opts" in *e*) set -e ;; esac
case "$_affine_nh_opts" in *u*) set -u ;; esac
unset -f _affine_nh_env _affine_nh_prepend
unset _affine_nh_opts
# shellcheck disable=SC2317
return "$_affine_nh_rc" 2>/dev/null || exit "$_affine_nh_rc"
