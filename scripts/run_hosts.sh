#!/usr/bin/env bash
# scripts/run_sim.sh with its nodes on separate network hosts: three namespaced hosts (plant, ctrl,
# rec; scripts/hosts.sh) joined by veth links through a bridge, DDS over UDP between them
# (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, config/fastdds_multihost.xml), removed again at the end.
#
#   scripts/run_hosts.sh [--place NODE=HOST ...] [--rate HOST=RATE ...] [run_sim.sh options ...]
#
#   --place NODE=HOST  put NODE (plant_node, controller_node, trajectory_node, recorder_node) on HOST
#                      (plant, ctrl or rec). Default: plant_node=plant controller_node=ctrl
#                      trajectory_node=ctrl recorder_node=rec
#   --rate HOST=RATE   a tc tbf rate limit both ways on HOST's link, e.g. --rate plant=1mbit
#   everything else goes to scripts/run_sim.sh (e.g. --mode realtime --duration 10 --out DIR).
#
# A lock-step run pays one network round trip per control period (about 2 ms here), so
# --mode realtime is what this is for. The MAVLink bridge (--plant mavlink) is not supported here:
# its emulator talks to 127.0.0.1. On real machines see docs/deployment.md.
# Needs root (network namespaces). Exit status: run_sim.sh's; 2 for bad arguments (an unknown node
# or host) or when the hosts cannot be made.
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
die_usage() { echo "run_hosts.sh: $*" >&2; echo "try: scripts/run_hosts.sh --help" >&2; exit 2; }

HOSTS=(plant ctrl rec)
NODES=(plant_node controller_node trajectory_node recorder_node)
declare -A PLACE=([plant_node]=plant [controller_node]=ctrl [trajectory_node]=ctrl [recorder_node]=rec)
RATES=()
SIM_ARGS=()
is_one_of() { local x="$1"; shift; local y; for y in "$@"; do [ "$x" = "$y" ] && return 0; done; return 1; }
while [ $# -gt 0 ]; do
    case "$1" in
        --place|--rate) [ $# -ge 2 ] || die_usage "$1 needs NAME=VALUE"; opt="$1"; kv="$2"; shift 2 ;;
        --place=*|--rate=*) opt="${1%%=*}"; kv="${1#*=}"; shift ;;
        -h|--help) sed -n '2,/^set -uo/p' "${BASH_SOURCE[0]}" | grep '^#' | sed 's/^# \{0,1\}//'; exit 0 ;;
        --plant|--plant=*|--mavlink-url|--mavlink-url=*) die_usage "--plant/--mavlink-url are not supported across hosts (the emulator talks to 127.0.0.1)" ;;
        *) SIM_ARGS+=("$1"); shift; continue ;;
    esac
    [[ "$kv" == *=* ]] || die_usage "$opt expects NAME=VALUE, got '$kv'"
    name="${kv%%=*}"; value="${kv#*=}"
    if [ "$opt" = --place ]; then
        is_one_of "$name" "${NODES[@]}" || die_usage "--place: unknown node '$name' (nodes: ${NODES[*]})"
        is_one_of "$value" "${HOSTS[@]}" || die_usage "--place $kv: unknown host '$value' (hosts: ${HOSTS[*]})"
        PLACE[$name]="$value"
    else
        is_one_of "$name" "${HOSTS[@]}" || die_usage "--rate $kv: unknown host '$name' (hosts: ${HOSTS[*]})"
        RATES+=("$name" "$value")
    fi
done

PREFIX="anh$$-"
HOSTS_SH=(bash "$REPO/scripts/hosts.sh" --prefix "$PREFIX")
"${HOSTS_SH[@]}" up --owner $$ "${HOSTS[@]}" | sed 's/^/[run_hosts] host /' || exit 2
[ "${PIPESTATUS[0]}" = 0 ] || exit 2
CHILD=""
SIGNALLED=""
cleanup() { "${HOSTS_SH[@]}" down; }
trap cleanup EXIT
# run_sim.sh runs in the background (so that this script can act on signals at once), and a
# background job of a script ignores SIGINT: both signals reach it as SIGTERM (a clean stop)
trap 'SIGNALLED=130; [ -n "$CHILD" ] && kill -TERM "$CHILD" 2>/dev/null' INT
trap 'SIGNALLED=143; [ -n "$CHILD" ] && kill -TERM "$CHILD" 2>/dev/null' TERM
for ((i = 0; i < ${#RATES[@]}; i += 2)); do
    "${HOSTS_SH[@]}" rate "${RATES[i]}" "${RATES[i + 1]}" || exit 2
    echo "[run_hosts] link of ${RATES[i]} limited to ${RATES[i + 1]} (tc tbf)"
done
placement=""; for n in "${NODES[@]}"; do placement+="$n=${PLACE[$n]} "; done
echo "[run_hosts] placement: $placement"
export AFFINE_NH_HOSTS_PREFIX="$PREFIX" AFFINE_NH_NODE_HOSTS="$placement"
export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET FASTRTPS_DEFAULT_PROFILES_FILE="$REPO/config/fastdds_multihost.xml"
bash "$REPO/scripts/run_sim.sh" "${SIM_ARGS[@]+"${SIM_ARGS[@]}"}" &
CHILD=$!
while :; do
    wait "$CHILD"; rc=$?
    kill -0 "$CHILD" 2>/dev/null || break   # wait returned for a trapped signal: wait again
done
exit "${SIGNALLED:-$rc}"
