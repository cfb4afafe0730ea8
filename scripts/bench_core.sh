#!/usr/bin/env bash
# Benchmark of affine_nh_core (not a test): the paper scenario (20 s at 1 kHz) against a per-step
# numpy baseline of the same loop, and the throughput of a batch of 1000 runs, measured in the
# same run and printed as ratios (targets: >= 5x and >= 200x); then (issue 11) the controller update with
# every robust option on against off (target <= 1.2x) and the batch with actuation delay, measurement
# noise and the options against the same baseline (target >= 100x); then (issue 13) the boat generated from
# its system file against the hand-written boat (target <= 1.5x) and the cold and cached load times of the file.
#   scripts/bench_core.sh [--repeat N] [--batch-runs N] [--batch-duration S] [--strict]
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$REPO/scripts/python_env.sh"
affine_nh_find_python bench_core "numpy, scipy, yaml" || exit 1
export PYTHONPATH="$REPO/src/affine_nh_core${PYTHONPATH:+:$PYTHONPATH}"
exec "$PY" "$REPO/benchmarks/bench_core.py" "$@"
