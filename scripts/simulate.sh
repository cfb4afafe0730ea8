#!/usr/bin/env bash
# Offline closed loop of affine_nh (no ROS needed): the paper's scenario by default.
#   scripts/simulate.sh [--config FILE] [--scenario NAME] [--duration S] [--rate HZ] [--out DIR]
#                       [--set KEY=VALUE ...] [--bag [DIR]]
# Writes timeseries.npz, fig2..fig5 PNGs, trajectory.png, summary.json, config.yaml into DIR
# (default runs/sim-<UTC timestamp>/); --bag also writes the run as an MCAP bag (default DIR/bag, see docs/bags.md). Exit 0 ok, 1 run stopped (partial data kept) or an output could not be written (disk full: named, the partial file removed), 2 bad input.
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

# shellcheck disable=SC1091
source "$REPO/scripts/python_env.sh"
affine_nh_find_python simulate "numpy, scipy, yaml, matplotlib" || exit 1
# The source trees first (they need no build): the CLI, the core, and affine_nh_bag for --bag.
export PYTHONPATH="$REPO/src/affine_nh_offline:$REPO/src/affine_nh_core:$REPO/src/affine_nh_bag${PYTHONPATH:+:$PYTHONPATH}"
export MPLBACKEND=Agg
exec "$PY" -m affine_nh_offline.cli "$@"
