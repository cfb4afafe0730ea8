#!/usr/bin/env bash
# Fault report (not a test): the node suite across separate network hosts (network namespaces made
# by scripts/hosts.sh, DDS over UDP), through partitions, crashes, restarts and a starved link;
# prints one table row per fault: time to neutral thrust, to stale status, to resumed control, to
# recovered tracking (|e1| back below its pre-fault median), peak |tau| after the fault against the
# pre-fault peak of the same run, and messages lost against sent.
#   scripts/bench_faults.sh [--only NAME] [--short] [--out DIR]
# --only NAME  only the faults whose name contains NAME (repeatable), e.g. --only partition
# --short      the tests' shorter windows (3 s before the fault, 6 s after) instead of 5 s / 12 s
# --out DIR    keep every scenario's bags, node logs and figures.json in DIR
# Needs root (network namespaces). About 4 minutes for all eight. docs/deployment.md has a copy.
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
case "${1:-}" in -h|--help) sed -n '2,/^set -uo/p' "${BASH_SOURCE[0]}" | grep '^#' | sed 's/^# \{0,1\}//'; exit 0 ;; esac
# shellcheck disable=SC1091
if ! { source "$REPO/scripts/env.sh" >/dev/null 2>&1 && python -c 'import rclpy, affine_nh_msgs.msg, affine_nh_ros, affine_nh_controller' >/dev/null 2>&1; }; then
    echo "[bench_faults] environment missing: running scripts/setup.sh" >&2
    bash "$REPO/scripts/setup.sh" || { echo "[bench_faults] scripts/setup.sh failed" >&2; exit 1; }
    # shellcheck disable=SC1091
    source "$REPO/scripts/env.sh" || exit 1
fi
# shellcheck disable=SC1091
source "$REPO/scripts/ros_domain.sh"
affine_nh_pick_domain
exec python "$REPO/benchmarks/bench_faults.py" "$@"
