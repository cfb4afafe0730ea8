#!/usr/bin/env bash
# Recorder benchmark: recorder_node throughput (msgs/s, MB/s, zero drops required) for
# ConstrainedState-sized messages against a naive baseline recorder measured in the same run
# (deserialise + re-encode with mcap-ros2-support in the callback; target >= 5x), and the bag
# size per recorded second of the paper run (run_sim.sh, lock-step).
#   scripts/bench_bag.sh            full: 20000 messages per trial, the 20 s paper run
#   scripts/bench_bag.sh --short    smoke test: 2000 messages, 2 s of the paper run
#   scripts/bench_bag.sh --messages N --work DIR   (bags and logs go to DIR; default a new /tmp dir)
# Uses ROS_DOMAIN_ID if set (else 30). Exit 0 when nothing was dropped, 1 otherwise (or a trial failed),
# 2 a bad option, 143/130 on SIGTERM/Ctrl-C (every process it started stopped first).
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$REPO/scripts/env.sh" >/dev/null 2>&1 || { bash "$REPO/scripts/setup.sh" && source "$REPO/scripts/env.sh"; } \
    || { echo "[bench_bag] environment not set up" >&2; exit 1; }
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-30}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export MPLBACKEND=Agg
exec python -m affine_nh_bag_nodes.bench "$@"
