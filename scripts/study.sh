#!/usr/bin/env bash
# Studies over the vectorised batch of affine_nh_core (no ROS needed).
#   scripts/study.sh robustness [--config FILE] [--vessel FILE|none] [--duration S] [--rate HZ]
#                               [--set KEY=VALUE ...] [--out DIR]
# robustness: actuation delay 0-50 ms x boundary layer (sgn, 0.1, 0.3, 1.0) over the paper scenario at
# 50 Hz for 120 s, plus the vessel defaults (config/vessel.yaml) over the same delays. Writes
# robustness.png (median |e1| of the last 20 s and Theta_hat drift against delay), robustness.csv and
# robustness.json into DIR (default runs/study-robustness-<UTC time>/). Exit 0 ok, 1 failed, 2 bad input.
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

# shellcheck disable=SC1091
source "$REPO/scripts/python_env.sh"
affine_nh_find_python study "numpy, scipy, yaml, matplotlib" || exit 1
export PYTHONPATH="$REPO/src/affine_nh_core${PYTHONPATH:+:$PYTHONPATH}"
export MPLBACKEND=Agg
exec "$PY" -m affine_nh_core.study "$@"
