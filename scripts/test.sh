#!/usr/bin/env bash
# Run the affine_nh test suite: set up (idempotent, scripts/setup.sh), enter the environment
# (scripts/env.sh), then pytest over test/. Extra arguments go to pytest:
#   scripts/test.sh                      the whole suite
#   scripts/test.sh test/core -k plant   a part of it
# Exits with pytest's exit code (non-zero on any failure; 5 when no test was collected).
set -uo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$REPO" || exit 1
T0=$SECONDS

echo "[test] step: setup (scripts/setup.sh)"
if ! bash "$REPO/scripts/setup.sh"; then
    echo "[test] FAILED: scripts/setup.sh failed; no tests were run" >&2
    exit 1
fi

echo "[test] step: environment (source scripts/env.sh)"
# shellcheck disable=SC1091
if ! source "$REPO/scripts/env.sh"; then
    echo "[test] FAILED: source scripts/env.sh failed; no tests were run" >&2
    exit 1
fi

PYTEST_ARGS=(-q -rA)
if [ "${CI:-}" = "true" ]; then
    PYTEST_ARGS+=(-p no:cacheprovider)
fi
LOG="$(mktemp -t affine_nh_pytest.XXXXXX.log)"
echo "[test] step: pytest ${PYTEST_ARGS[*]} $* (ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE)"
python -m pytest "${PYTEST_ARGS[@]}" "$@" 2>&1 | tee "$LOG"
rc=${PIPESTATUS[0]}

summary="$(grep -E '^(=+ )?[0-9]+ (passed|failed|error|errors|skipped|deselected|xfailed|xpassed|warnings?)|^(=+ )?no tests ran' "$LOG" | tail -n 1)"
rm -f "$LOG"
if [ -z "$summary" ]; then   # none with an extra -q (pytest -qq), or when pytest was killed
    [ "$rc" = 0 ] && summary="<no summary line (quiet output)>" || summary="<no summary line: pytest did not finish>"
fi
echo "[test] pytest summary: $summary"
case "$rc" in
    0) echo "[test] PASSED (exit 0) in $((SECONDS - T0)) s including setup" ;;
    5) echo "[test] FAILED: pytest collected no tests (exit 5)" >&2 ;;
    *) echo "[test] FAILED: pytest exit code $rc, after $((SECONDS - T0)) s" >&2 ;;
esac
exit "$rc"
