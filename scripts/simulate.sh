#!/usr/bin/env bash
# Offline closed loop of affine_nh (no ROS needed): the paper's scenario by default.
#   scripts/simulate.sh [--config FILE] [--scenario NAME] [--duration S] [--rate HZ] [--out DIR]
#                       [--set KEY=VALUE ...] [--bag [DIR]]
# Writes timeseries.npz, fig2..fig5 PNGs, trajectory.png, summary.json, config.yaml into DIR
# (default runs/sim-<UTC timestamp>/); --bag also writes the run as an MCAP bag (default DIR/bag, see docs/bags.md). Exit 0 ok, 1 run stopped (partial data kept), 2 bad input.
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

PY=""
if [ -f "$REPO/scripts/env.sh" ]; then
    # shellcheck disable=SC1091
    if source "$REPO/scripts/env.sh" >/dev/null 2>&1 && command -v python >/dev/null 2>&1; then
        PY="$(command -v python)"
    fi
fi
if [ -z "$PY" ] && [ -x "$REPO/.venv/bin/python" ]; then
    PY="$REPO/.venv/bin/python"
fi
if [ -z "$PY" ] || ! "$PY" -c "import numpy, scipy, yaml, matplotlib" >/dev/null 2>&1; then
    echo "[simulate] environment missing: running scripts/setup.sh" >&2
    bash "$REPO/scripts/setup.sh" || { echo "[simulate] scripts/setup.sh failed" >&2; exit 1; }
    PY="$REPO/.venv/bin/python"
fi
# The source tree of affine_nh_core first (it needs no build).
export PYTHONPATH="$REPO/src/affine_nh_core:$REPO/src/affine_nh_bag${PYTHONPATH:+:$PYTHONPATH}"  # affine_nh_bag: --bag
export MPLBACKEND=Agg
exec "$PY" -m affine_nh_core.cli "$@"
