#!/usr/bin/env bash
# The MAVLink vehicle emulator: the paper's boat (affine_nh_core) behind a MAVLink endpoint, as an
# autopilot presents it (HEARTBEAT, LOCAL_POSITION_NED + ATTITUDE or ODOMETRY, MANUAL_CONTROL in).
# A plain process, no ROS. Run the bridge against it (scripts/run_sim.sh --plant mavlink does both).
#
#   scripts/vehicle_emulator.sh [--url udpout:127.0.0.1:14650] [--telemetry-rate 50]
#       [--noise-position M] [--noise-velocity M/S] [--noise-yaw RAD] [--noise-yaw-rate RAD/S]
#       [--latency S] [--thruster-time-constant S] [--telemetry local_position|odometry]
#       [--start-disarmed] [--no-hold] [--record FILE.jsonl] [--config FILE] [--set KEY=VALUE]
#       [--vehicle-config FILE] [--vehicle-set vehicle.KEY=VALUE] [--duration S]
#
# --help lists every option. See docs/vehicle-bridge.md. Exit 0 stopped, 2 bad input.
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$REPO/scripts/python_env.sh"
affine_nh_find_python vehicle_emulator "numpy, yaml, pymavlink" || exit 1
# The source trees first: the emulator needs no colcon build (affine_nh_core + pymavlink only).
export PYTHONPATH="$REPO/src/affine_nh_core:$REPO/src/affine_nh_sim${PYTHONPATH:+:$PYTHONPATH}"
export PYTHONUNBUFFERED=1
AFFINE_NH_PROG=vehicle_emulator.sh exec "$PY" -m affine_nh_sim.vehicle_emulator --config "${AFFINE_NH_EMULATOR_CONFIG:-$REPO/config/paper.yaml}" "$@"
