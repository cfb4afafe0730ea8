#!/usr/bin/env bash
# The lifecycle of a managed node of the suite, where ros2cli (`ros2 lifecycle`) is absent:
#
#   scripts/lifecycle.sh [--domain ID] [--namespace NS] [--timeout S] NODE get|configure|activate|deactivate|cleanup|shutdown
#
#   NODE         controller_node or vehicle_bridge (the suite's managed nodes)
#   get          prints the node's state and the transitions it allows
#   configure .. shutdown  triggers that transition and prints the new state
#   --domain ID  the ROS_DOMAIN_ID of the run; default: $ROS_DOMAIN_ID if set, else the domain of the
#                one scripts/run_sim.sh running on this machine (from its lock file; your own runs
#                first; the run used is named on stderr; run_sim.sh also prints "ROS_DOMAIN_ID=N"
#                when it starts); with several runs, --domain chooses
#   --namespace  default /affine_nh;  --timeout S: wait for the node this long (default 10 s)
#
# With a full ROS install `ros2 lifecycle set /affine_nh/controller_node activate` does the same.
# Exit status: 0 done; 1 the node was not found on the graph within the timeout (the message names the
# node, namespace and domain), or the state machine refused the transition (the message names the
# current state and the allowed transitions), or it failed; 2 bad usage (unknown node or command).
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '2,/^set -uo/p' "${BASH_SOURCE[0]}" | grep '^#' | sed 's/^# \{0,1\}//'; }
die_usage() { echo "lifecycle.sh: $*" >&2; echo "usage: scripts/lifecycle.sh [--domain ID] [--namespace NS] [--timeout S] NODE get|configure|activate|deactivate|cleanup|shutdown (--help for more)" >&2; exit 2; }

DOMAIN=""
ARGS=()
POSITIONAL=()
while [ $# -gt 0 ]; do
    case "$1" in
        --domain) [ $# -ge 2 ] || die_usage "--domain needs a ROS_DOMAIN_ID"; DOMAIN="$2"; shift 2 ;;
        --domain=*) DOMAIN="${1#*=}"; shift ;;
        --namespace|--timeout) [ $# -ge 2 ] || die_usage "$1 needs a value"; ARGS+=("$1" "$2"); shift 2 ;;
        --namespace=*|--timeout=*) ARGS+=("$1"); shift ;;
        -h|--help) usage; exit 0 ;;
        -*) die_usage "unknown option '$1'" ;;
        *) POSITIONAL+=("$1"); shift ;;
    esac
done
for ((i = 0; i < ${#ARGS[@]}; i++)); do   # the values checked here: one usage, this script's (not Python's)
    opt="${ARGS[$i]}"; val=""
    case "$opt" in --*=*) val="${opt#*=}"; opt="${opt%%=*}" ;; *) i=$((i + 1)); val="${ARGS[$i]}" ;; esac
    case "$opt" in
        --timeout) [[ "$val" =~ ^[0-9]*\.?[0-9]+([eE][-+]?[0-9]+)?$ ]] && awk -v t="$val" 'BEGIN { exit !(t > 0 && t < 1e308) }' \
                       || die_usage "--timeout must be a finite number of seconds > 0, got '$val'" ;;   # 1e400: awk's inf
        --namespace) [[ "$val" =~ ^/[A-Za-z0-9_/]*$ ]] || die_usage "--namespace must be an absolute ROS namespace such as /affine_nh, got '$val'" ;;
    esac
done
[ "${#POSITIONAL[@]}" = 2 ] || die_usage "expected NODE and COMMAND, got ${#POSITIONAL[@]} argument(s)"
NODE="${POSITIONAL[0]}"; COMMAND="${POSITIONAL[1]}"
case "${NODE##*/}" in controller_node|vehicle_bridge) ;; *) die_usage "unknown node '$NODE' (managed nodes: controller_node, vehicle_bridge)" ;; esac
case "$COMMAND" in get|configure|activate|deactivate|cleanup|shutdown) ;; *) die_usage "unknown command '$COMMAND' (get, configure, activate, deactivate, cleanup, shutdown)" ;; esac

if [ -n "$DOMAIN" ]; then
    [[ "$DOMAIN" =~ ^[0-9]+$ ]] && [ "$DOMAIN" -le 232 ] || die_usage "--domain must be a number in 0-232, got '$DOMAIN'"
    export ROS_DOMAIN_ID="$DOMAIN"
elif [ -z "${ROS_DOMAIN_ID:-}" ]; then
    # the domain of the one running run_sim.sh: its lock file is held (flock) while it runs, and says
    # "pid P: run_sim.sh --out OUT"; a run of this user (the uid of process P) is preferred to other users'
    LOCK_DIR="${AFFINE_NH_DOMAIN_DIR:-/tmp/affine_nh_domains}"
    HELD=(); MINE=()
    for f in "$LOCK_DIR"/run_sim-*.lock; do
        [ -e "$f" ] || continue
        flock -n "$f" true 2>/dev/null && continue
        id="${f##*/run_sim-}"; id="${id%.lock}"; HELD+=("$id")
        pid="$(sed -n '1s/^pid \([0-9]*\): .*/\1/p' "$f" 2>/dev/null)"
        [ -n "$pid" ] && [ "$(stat -c %u "/proc/$pid" 2>/dev/null)" = "$(id -u)" ] && MINE+=("$id")
    done
    [ "${#MINE[@]}" -gt 0 ] && HELD=("${MINE[@]}")
    case "${#HELD[@]}" in
        1) export ROS_DOMAIN_ID="${HELD[0]}"
           holder="$(head -n 1 "$LOCK_DIR/run_sim-$ROS_DOMAIN_ID.lock" 2>/dev/null)"   # pid P: run_sim.sh --out OUT
           pid="${holder#pid }"; pid="${pid%%:*}"; what="${holder#*: }"
           owner=""; [ "${#MINE[@]}" = 0 ] && owner=", a run of user $(stat -c %U "/proc/$pid" 2>/dev/null || echo unknown), not yours"
           echo "lifecycle.sh: using ROS_DOMAIN_ID=$ROS_DOMAIN_ID of ${what%% *} PID $pid (${what#* }$owner); --domain ID chooses another" >&2 ;;
        0) echo "lifecycle.sh: no running scripts/run_sim.sh found (no held lock in $LOCK_DIR) and ROS_DOMAIN_ID is not set: give --domain ID (run_sim.sh prints its ROS_DOMAIN_ID)" >&2; exit 1 ;;
        *) runs=""   # each domain with its run's --out, as its lock file says ("pid P: run_sim.sh --out OUT")
           for id in "${HELD[@]}"; do
               holder="$(head -n 1 "$LOCK_DIR/run_sim-$id.lock" 2>/dev/null)"
               runs+="${runs:+; }$id (${holder#*: })"
           done
           echo "lifecycle.sh: ${#HELD[@]} runs$([ "${#MINE[@]}" -gt 0 ] && echo " of yours") are on this machine (ROS_DOMAIN_ID $runs): choose one with --domain ID" >&2; exit 2 ;;
    esac
fi
# shellcheck disable=SC1091
source "$REPO/scripts/env.sh" >/dev/null 2>&1 || { echo "lifecycle.sh: the environment is not built (run scripts/setup.sh)" >&2; exit 1; }
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
AFFINE_NH_PROG=lifecycle.sh exec python -m affine_nh_ros.lifecycle "${ARGS[@]+"${ARGS[@]}"}" "$NODE" "$COMMAND"
