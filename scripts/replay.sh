#!/usr/bin/env bash
# Replay a bag (ours or any rosbag2 mcap bag) onto the ROS graph of ROS_DOMAIN_ID.
#   scripts/replay.sh BAG [--rate R] [--topics T1 T2 ...] [--loop] [--clock]
#       publishes the recorded messages (bit-exact CDR) with their recorded timing scaled by R
#       and their recorded QoS; --clock also publishes /clock with the bag's time. Cut short by
#       Ctrl-C/SIGTERM (--loop's only end): exit 130/143, saying how far it got.
#   scripts/replay.sh BAG --controller [--config FILE] [--set KEY=VALUE ...]
#       replays the recorded state and reference, lock-step, into a fresh controller_node and
#       compares its tau with the recorded control_input: prints the max |difference|;
#       exit 0 when reproduced bit for bit, 1 when any period differs, the bag is incomplete (e.g. its
#       data ends early) or the controller died, 2 for a bag with a gap (a dropped chunk). It runs
#       on ROS_DOMAIN_ID if set, else on a free domain in 1-49, held like run_sim.sh's.
# Exit 2 on an unreadable bag or bad arguments. Needs the built workspace (scripts/setup.sh).
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '2,13p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'; }
[ $# -ge 1 ] || { usage >&2; exit 2; }
case "$1" in -h|--help) usage; exit 0 ;; esac
# shellcheck disable=SC1091
source "$REPO/scripts/env.sh" >/dev/null || { bash "$REPO/scripts/setup.sh" >&2 && source "$REPO/scripts/env.sh"; } \
    || { echo "replay.sh: environment not set up (scripts/setup.sh failed)" >&2; exit 1; }
EXE="$(python -c 'from ament_index_python.packages import get_package_prefix as p; print(p("affine_nh_bag_nodes"))' 2>/dev/null)/lib/affine_nh_bag_nodes/replay_node"
[ -x "$EXE" ] || { echo "replay.sh: replay_node is not built: run scripts/setup.sh" >&2; exit 1; }

BAG="$1"; shift
# value MESSAGE "$@": an option's value, refused when missing or the next option ("--config --set ...")
value() { local msg="$1"; shift; [ $# -ge 2 ] && [ "${2#--}" = "$2" ] \
    || { echo "replay.sh: $msg${2:+, got '$2'}" >&2; usage >&2; exit 2; }; }
CONTROLLER=0; CONTROLLER_ARGS=(); PARAMS=(); TOPICS=()
while [ $# -gt 0 ]; do
    case "$1" in
        --controller) CONTROLLER=1 ;;
        --config) value "--config needs a file" "$@"; CONTROLLER_ARGS+=(--config "$2"); shift ;;
        --set) value "--set needs KEY=VALUE" "$@"; CONTROLLER_ARGS+=(--set "$2"); shift ;;
        --timeout) value "--timeout needs seconds" "$@"; CONTROLLER_ARGS+=(--timeout "$2"); shift ;;
        --rate) value "--rate needs a factor" "$@"; PARAMS+=(-p "rate:=$2"); shift ;;
        --loop) PARAMS+=(-p loop:=true) ;;
        --clock) PARAMS+=(-p clock:=true) ;;
        --topics) shift; while [ $# -gt 0 ] && [ "${1#--}" = "$1" ]; do TOPICS+=("$1"); shift; done; continue ;;
        *) echo "replay.sh: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
    esac
    shift
done
if [ "$CONTROLLER" = 1 ]; then  # a check of its own: on a domain no other run uses (held like run_sim.sh's)
    export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
    # shellcheck disable=SC1091
    source "$REPO/scripts/ros_domain.sh"
    affine_nh_pick_domain "replay.sh --controller" "replay.sh --controller $BAG" || exit 2
    exec "$EXE" --controller "$BAG" "${CONTROLLER_ARGS[@]+"${CONTROLLER_ARGS[@]}"}"
fi
if [ ${#TOPICS[@]} -gt 0 ]; then
    LIST="$(printf "'%s'," "${TOPICS[@]}")"
    PARAMS+=(-p "topics:=[${LIST%,}]")
fi
AFFINE_NH_PROG=replay.sh exec "$EXE" --ros-args -p "bag:=$BAG" "${PARAMS[@]}"
