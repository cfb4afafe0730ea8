#!/usr/bin/env bash
# Figures and summary of a recorded (ROS) or offline (simulate.sh --bag) bag; no ROS needed.
#   scripts/analyze.sh BAG [BAG_B] [--out DIR] [--scenario NAME] [--config FILE] [--labels A,B]
# Writes fig2_e1.png, fig3_e1_dot.png, fig4_theta_hat_e_lambda.png, fig5_tau.png, trajectory.png
# and summary.json (same keys as the offline summary; summary_2.json for BAG_B, whose run is
# overlaid on the figures) into DIR (default: <BAG>_analysis next to the bag); prints DIR.
# A topic missing from a bag is named on stderr and left out. Exit 0 ok, 1 an output could not be
# written (disk full: the file named, the partial one removed), 2 unreadable bag/bad input.
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$REPO/scripts/python_env.sh"
affine_nh_find_python analyze "numpy, yaml, matplotlib, mcap, mcap_ros2" || exit 1
export PYTHONPATH="$REPO/src/affine_nh_bag:$REPO/src/affine_nh_core${PYTHONPATH:+:$PYTHONPATH}"
export MPLBACKEND=Agg
AFFINE_NH_PROG=analyze.sh exec "$PY" -m affine_nh_bag.cli analyze "$@"
