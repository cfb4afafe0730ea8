#!/usr/bin/env bash
# Inspect and repair MCAP bags (rosbag2 layout) of affine_nh or any ROS 2 Jazzy mcap recording.
#   scripts/bag.sh info BAG [--json]      topics, types, counts, duration, rates, lost messages
#   scripts/bag.sh repair BAG [--out DIR] complete a killed/truncated recording (summary, index,
#                                         metadata.yaml); in place unless --out; reports recovered counts
# Exit 0 ok, 2 the bag cannot be read or is being recorded now (the message names the file and the
# problem), 1 the repaired bag cannot be written (a full disk; the original is untouched), 141 stdout closed by
# its reader (`bag.sh info BAG | head -1`: silent, the work done, as `yes | head`). No ROS needed.
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$REPO/scripts/python_env.sh"
affine_nh_find_python bag "yaml, mcap, mcap_ros2" || exit 1
export PYTHONPATH="$REPO/src/affine_nh_bag:$REPO/src/affine_nh_core${PYTHONPATH:+:$PYTHONPATH}"
exec "$PY" -m affine_nh_bag.cli "$@"
