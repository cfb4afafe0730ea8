#!/usr/bin/env bash
# Benchmark of the ROS node suite (not a test); prints figures with baselines measured in the same run.
#   scripts/bench_ros.sh [--duration S] [--lockstep-duration S] [--round-trips N] [--out DIR]
#                        [--trigger arrival|timer|state]
#                        [--scheduling auto|off]
# Real time at 1 kHz for S s (default 60): share of control periods > 1.5 ms (target < 0.1%) and
# p50/p99/max of the state-to-command latency (target p99 < 1 ms), against an empty rclpy timer and
# a bare two-process round trip. Lock-step at 1 kHz (default 20 s): simulated s per wall s (target
# >= 2), against the offline closed loop. Both runs as three processes and as one (affine_nh_bringup
# suite, run_sim.sh --processes one), compared in the same run. A short smoke run: --duration 3 --lockstep-duration 2.
# --scheduling auto (default): the real-time run's nodes under SCHED_FIFO and pinned to CPUs when
# permitted (it prints which); off: normal scheduling.
# Holds ROS_DOMAIN_ID if set, else a free one in 1-49, like run_sim.sh (a domain another run holds: exit 2).
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
if ! { source "$REPO/scripts/env.sh" >/dev/null 2>&1 && python -c 'import rclpy, affine_nh_msgs.msg, affine_nh_ros, affine_nh_controller' >/dev/null 2>&1; }; then
    echo "[bench_ros] environment missing: running scripts/setup.sh" >&2
    bash "$REPO/scripts/setup.sh" || { echo "[bench_ros] scripts/setup.sh failed" >&2; exit 1; }
    # shellcheck disable=SC1091
    source "$REPO/scripts/env.sh" || exit 1
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
# shellcheck disable=SC1091
source "$REPO/scripts/ros_domain.sh"
affine_nh_pick_domain bench_ros.sh "bench_ros.sh $*" || exit 2
exec python "$REPO/benchmarks/bench_ros.py" "$@"
