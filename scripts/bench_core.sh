#!/usr/bin/env bash
# Benchmark of affine_nh_core (not a test): the paper scenario (20 s at 1 kHz) against a per-step
# numpy baseline of the same loop, and the throughput of a batch of 1000 runs, measured in the
# same run and printed as ratios (targets: >= 5x and >= 200x).
#   scripts/bench_core.sh [--repeat N] [--batch-runs N] [--batch-duration S] [--strict]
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
if [ -z "$PY" ] || ! "$PY" -c "import numpy, scipy, yaml" >/dev/null 2>&1; then
    echo "[bench_core] environment missing: running scripts/setup.sh" >&2
    bash "$REPO/scripts/setup.sh" || { echo "[bench_core] scripts/setup.sh failed" >&2; exit 1; }
    PY="$REPO/.venv/bin/python"
fi
export PYTHONPATH="$REPO/src/affine_nh_core${PYTHONPATH:+:$PYTHONPATH}"
exec "$PY" "$REPO/benchmarks/bench_core.py" "$@"
