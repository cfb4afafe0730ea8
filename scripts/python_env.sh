# Sourced by the scripts that need only Python (no colcon build): sets PY to an interpreter that
# imports the given modules, via scripts/env.sh (venv or /opt/ros), else .venv/, else after
# running scripts/setup.sh.   Usage: source scripts/python_env.sh LABEL "numpy, yaml"
# shellcheck shell=bash
affine_nh_find_python() {
    local label="$1" modules="$2" repo
    repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
    PY=""
    # shellcheck disable=SC1091
    if source "$repo/scripts/env.sh" >/dev/null 2>&1 && command -v python >/dev/null 2>&1; then
        PY="$(command -v python)"
    fi
    if [ -z "$PY" ] && [ -x "$repo/.venv/bin/python" ]; then
        PY="$repo/.venv/bin/python"
    fi
    if [ -z "$PY" ] || ! "$PY" -c "import $modules" >/dev/null 2>&1; then
        echo "[$label] environment missing: running scripts/setup.sh" >&2
        if ! bash "$repo/scripts/setup.sh" >&2; then
            # the Python part may be there without the workspace (a clone path colcon cannot build in)
            if [ -x "$repo/.venv/bin/python" ] && "$repo/.venv/bin/python" -c "import $modules" >/dev/null 2>&1; then
                PY="$repo/.venv/bin/python"; echo "[$label] continuing without the ROS workspace (not needed here)" >&2; return 0
            fi
            echo "[$label] scripts/setup.sh failed" >&2; return 1
        fi
        # shellcheck disable=SC1091
        source "$repo/scripts/env.sh" >/dev/null 2>&1
        PY="$(command -v python)"
    fi
}
