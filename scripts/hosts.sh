#!/usr/bin/env bash
# Separate network hosts on one machine: Linux network namespaces joined by veth links to a bridge
# (itself in a namespace of its own), for multi-host runs and fault tests. Needs root (or
# CAP_NET_ADMIN) and iproute2's `ip` and `tc`. Addresses exist only inside the namespaces.
#
#   scripts/hosts.sh up [--owner PID] HOST [HOST ...]   make the hosts (namespace PREFIX<HOST>, eth0 at
#                                       SUBNET.<10+i>/24, lo up) and the switch PREFIX_sw; with
#                                       --owner, a watcher removes them all when process PID ends
#   scripts/hosts.sh down               remove them: every process inside is stopped (TERM, then KILL)
#   scripts/hosts.sh exec HOST CMD ...  run CMD on HOST (exec: CMD keeps this process id)
#   scripts/hosts.sh link HOST up|down  connect / cut HOST's link to the switch (both ends)
#   scripts/hosts.sh rate HOST RATE|off a token-bucket (tc tbf) rate limit both ways on HOST's link,
#                                       e.g. 1mbit; off removes it
#   scripts/hosts.sh addr HOST          print HOST's address
#   scripts/hosts.sh list               print "HOST NAMESPACE ADDRESS" per host
#
# Options (before the command or after it): --prefix P (namespace name prefix, default
# $AFFINE_NH_HOSTS_PREFIX or anh-; one set of hosts per prefix), --subnet A.B.C (default 10.203.14).
# Host names: a lower-case letter then up to 11 letters or digits. Fast DDS between hosts must not
# use its shared-memory transport (/dev/shm is common to all namespaces): use
# config/fastdds_multihost.xml and ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (docs/deployment.md).
# Exit status: 0 done, 2 bad input (a host that exists, an unknown host, no `ip`, no permission),
# with nothing half-made left behind; 1 another failure.
set -uo pipefail

usage() { sed -n '2,/^set -uo/p' "${BASH_SOURCE[0]}" | grep '^#' | sed 's/^# \{0,1\}//'; }
die() { echo "hosts.sh: $*" >&2; exit 2; }
fail() { echo "hosts.sh: $*" >&2; exit 1; }
# need_value MESSAGE "$@": an option's value is there and is not the next option
need_value() { local msg="$1"; shift; [ $# -ge 2 ] && [ "${2#--}" = "$2" ] || die "$msg${2:+, got '$2'}"; }

PREFIX="${AFFINE_NH_HOSTS_PREFIX:-anh-}"
SUBNET="10.203.14"
OWNER=""
ARGS=()
while [ $# -gt 0 ]; do
    case "$1" in
        --prefix) need_value "--prefix needs a value" "$@"; PREFIX="$2"; shift 2 ;;
        --prefix=*) PREFIX="${1#*=}"; shift ;;
        --subnet) need_value "--subnet needs A.B.C" "$@"; SUBNET="$2"; shift 2 ;;
        --subnet=*) SUBNET="${1#*=}"; shift ;;
        --owner) need_value "--owner needs a process id" "$@"; OWNER="$2"; shift 2 ;;
        --owner=*) OWNER="${1#*=}"; shift ;;
        -h|--help) usage; exit 0 ;;
        --) shift; ARGS+=("$@"); break ;;
        *) ARGS+=("$1"); shift
           # after `exec HOST` everything is the command
           if [ "${#ARGS[@]}" -eq 2 ] && [ "${ARGS[0]}" = exec ]; then ARGS+=("$@"); break; fi ;;
    esac
done
set -- "${ARGS[@]+"${ARGS[@]}"}"
[ $# -ge 1 ] || { usage >&2; exit 2; }
COMMAND="$1"; shift

[[ "$PREFIX" =~ ^[A-Za-z0-9][A-Za-z0-9_.-]{0,15}$ ]] || die "--prefix must be 1-16 letters, digits, '.', '_' or '-', got '$PREFIX'"
[[ "$SUBNET" =~ ^(10\.[0-9]{1,3}|192\.168|172\.(1[6-9]|2[0-9]|3[01]))\.[0-9]{1,3}$ ]] \
    || die "--subnet must be the first three octets of a private /24 (10.x.y, 172.16-31.x, 192.168.x), got '$SUBNET'"
[ -z "$OWNER" ] || [[ "$OWNER" =~ ^[0-9]+$ ]] || die "--owner must be a process id, got '$OWNER'"
[ -z "$OWNER" ] || kill -0 "$OWNER" 2>/dev/null || die "--owner $OWNER: no such process (the hosts would be removed at once)"
command -v ip >/dev/null 2>&1 || die "the 'ip' command (iproute2) is not on PATH; install iproute2"

STATE_DIR="${AFFINE_NH_HOSTS_STATE:-/run/affine_nh_hosts}/$PREFIX"
SWITCH="${PREFIX}_sw"

ns_exists() { ip netns list 2>/dev/null | awk '{print $1}' | grep -qxF "$1"; }
hosts_of_set() { [ -f "$STATE_DIR/hosts" ] && awk '{print $1}' "$STATE_DIR/hosts"; }
host_line() {  # host_line HOST: "HOST INDEX ADDRESS" or exit 2 naming the known hosts
    local line
    line="$(awk -v h="$1" '$1 == h' "$STATE_DIR/hosts" 2>/dev/null)"
    [ -n "$line" ] && ns_exists "$PREFIX$1" && { echo "$line"; return 0; }
    die "unknown host '$1' (hosts of prefix $PREFIX: $(hosts_of_set | tr '\n' ' ' | sed 's/ $//' || true); none? run: scripts/hosts.sh up HOST ...)"
}

stop_processes() {  # stop_processes NS: TERM then KILL every process in network namespace NS
    local pids i
    pids="$(ip netns pids "$1" 2>/dev/null | tr '\n' ' ')"
    [ -n "${pids// /}" ] || return 0
    # shellcheck disable=SC2086
    kill -TERM $pids 2>/dev/null
    for i in $(seq 1 30); do
        pids="$(ip netns pids "$1" 2>/dev/null | tr '\n' ' ')"
        [ -n "${pids// /}" ] || return 0
        sleep 0.1
    done
    # shellcheck disable=SC2086
    kill -KILL $pids 2>/dev/null
    sleep 0.1
}

remove_set() {  # every namespace of this prefix (from the state file, and any by name), the watcher, the state
    local ns watcher
    if [ -f "$STATE_DIR/watcher" ]; then
        watcher="$(cat "$STATE_DIR/watcher")"
        [ "$watcher" != "${WATCHER_SELF:-}" ] && kill "$watcher" 2>/dev/null
    fi
    for ns in $(hosts_of_set | sed "s/^/$PREFIX/") "$SWITCH"; do
        ns_exists "$ns" || continue
        stop_processes "$ns"
        ip netns del "$ns" 2>/dev/null || echo "hosts.sh: could not delete namespace $ns" >&2
    done
    rm -rf "$STATE_DIR"
}

cmd_up() {
    local host i=0 ns addr existing
    [ $# -ge 1 ] || die "up needs at least one host name"
    [ $# -le 8 ] || die "up makes at most 8 hosts, got $#"
    for host in "$@"; do
        [[ "$host" =~ ^[a-z][a-z0-9]{0,11}$ ]] || die "host name '$host': a lower-case letter then up to 11 letters or digits"
        [ "$(printf '%s\n' "$@" | grep -cxF "$host")" = 1 ] || die "host '$host' named twice"
    done
    if [ "$(id -u)" != 0 ] && ! ip netns add "${PREFIX}_probe$$" 2>/dev/null; then
        die "permission denied: network namespaces need root (or CAP_NET_ADMIN); run as root"
    fi
    ip netns del "${PREFIX}_probe$$" 2>/dev/null
    [ -e "$STATE_DIR" ] && die "a set of hosts with prefix '$PREFIX' exists already ($(hosts_of_set | tr '\n' ' ')); remove it with: scripts/hosts.sh --prefix $PREFIX down"
    for ns in "$SWITCH" $(printf "$PREFIX%s\n" "$@"); do
        ns_exists "$ns" && die "network namespace '$ns' exists already (not made by this set); choose another --prefix or host name"
    done
    # from here on, anything that fails or interrupts removes what was made
    mkdir -p "$STATE_DIR" || fail "cannot create $STATE_DIR"
    : >"$STATE_DIR/hosts"
    trap 'remove_set; exit 130' INT TERM HUP
    step() { "$@" 2>"$STATE_DIR/error" || { existing="$(cat "$STATE_DIR/error")"; remove_set
             case "$existing" in *"Operation not permitted"*|*"Permission denied"*)
                 die "permission denied: '$*' ($existing); network namespaces need root" ;; esac
             fail "'$*' failed: $existing; nothing was left behind"; }; }
    step ip netns add "$SWITCH"
    step ip -n "$SWITCH" link add br0 type bridge
    step ip -n "$SWITCH" link set br0 up
    step ip -n "$SWITCH" link set lo up
    for host in "$@"; do
        i=$((i + 1))
        ns="$PREFIX$host"
        addr="$SUBNET.$((10 + i))"
        step ip netns add "$ns"
        echo "$host $i $addr" >>"$STATE_DIR/hosts"
        step ip link add eth0 netns "$ns" type veth peer name "p$i" netns "$SWITCH"
        step ip -n "$SWITCH" link set "p$i" master br0
        step ip -n "$SWITCH" link set "p$i" up
        step ip -n "$ns" addr add "$addr/24" dev eth0
        step ip -n "$ns" link set lo up
        step ip -n "$ns" link set eth0 up
        step ip -n "$ns" route add 224.0.0.0/4 dev eth0   # DDS discovery multicast (SPDP) goes out eth0
    done
    rm -f "$STATE_DIR/error"
    if [ -n "$OWNER" ]; then
        setsid bash "${BASH_SOURCE[0]}" --prefix "$PREFIX" _watch "$OWNER" >/dev/null 2>&1 </dev/null &
        echo "$!" >"$STATE_DIR/watcher"
    fi
    trap - INT TERM HUP
    cmd_list
}

cmd_watch() {  # _watch PID: remove the set once PID has ended (a test killed with SIGKILL leaves nothing)
    WATCHER_SELF=$$
    while kill -0 "$1" 2>/dev/null; do sleep 0.5; done
    remove_set
}

cmd_list() {
    [ -f "$STATE_DIR/hosts" ] || return 0
    while read -r host _ addr; do echo "$host $PREFIX$host $addr"; done <"$STATE_DIR/hosts"
}

cmd_link() {
    local host index state line
    [ $# = 2 ] || die "usage: link HOST up|down"
    line="$(host_line "$1")" || exit 2; read -r host index _ <<<"$line"
    state="$2"
    case "$state" in up|down) ;; *) die "link: state must be up or down, got '$state'" ;; esac
    ip -n "$SWITCH" link set "p$index" "$state" || fail "could not set the switch port of $host $state"
    ip -n "$PREFIX$host" link set eth0 "$state" || fail "could not set eth0 of $host $state"
    if [ "$state" = up ]; then   # an interface brought down loses its multicast route
        ip -n "$PREFIX$host" route replace 224.0.0.0/4 dev eth0 || fail "could not restore the multicast route of $host"
    fi
}

cmd_rate() {
    local host index rate line
    [ $# = 2 ] || die "usage: rate HOST RATE|off (RATE as tc writes it, e.g. 1mbit, 500kbit)"
    line="$(host_line "$1")" || exit 2; read -r host index _ <<<"$line"
    rate="$2"
    command -v tc >/dev/null 2>&1 || die "the 'tc' command (iproute2) is not on PATH"
    if [ "$rate" = off ]; then
        ip netns exec "$PREFIX$host" tc qdisc del dev eth0 root 2>/dev/null
        ip netns exec "$SWITCH" tc qdisc del dev "p$index" root 2>/dev/null
        return 0
    fi
    [[ "$rate" =~ ^[0-9]+(\.[0-9]+)?(bit|kbit|mbit|gbit)$ ]] || die "rate: expected e.g. 1mbit or 500kbit, got '$rate'"
    # tbf both ways: host -> switch on eth0, switch -> host on the switch port; a 32 kbit bucket, and
    # packets that would wait longer than 50 ms are dropped
    ip netns exec "$PREFIX$host" tc qdisc replace dev eth0 root tbf rate "$rate" burst 32kbit latency 50ms \
        || fail "tc tbf on $host eth0 failed"
    ip netns exec "$SWITCH" tc qdisc replace dev "p$index" root tbf rate "$rate" burst 32kbit latency 50ms \
        || fail "tc tbf on the switch port of $host failed"
}

case "$COMMAND" in
    up) cmd_up "$@" ;;
    down) [ $# = 0 ] || die "down takes no host names (it removes the whole set of prefix $PREFIX)"
          remove_set ;;
    exec) [ $# -ge 2 ] || die "usage: exec HOST CMD [ARG ...]"
          host_line "$1" >/dev/null || exit 2
          ns="$PREFIX$1"; shift
          exec ip netns exec "$ns" "$@" ;;
    link) cmd_link "$@" ;;
    rate) cmd_rate "$@" ;;
    addr) [ $# = 1 ] || die "usage: addr HOST"; line="$(host_line "$1")" || exit 2; read -r _ _ addr <<<"$line"; echo "$addr" ;;
    list) cmd_list ;;
    _watch) cmd_watch "$@" ;;
    *) die "unknown command '$COMMAND' (up, down, exec, link, rate, addr, list; --help)" ;;
esac
