# shellcheck shell=bash
# Sourced by run_sim.sh and bench_ros.sh:   source scripts/ros_domain.sh; affine_nh_pick_domain NAME [WHAT] || exit 2
# Holds a ROS_DOMAIN_ID for this run and exports it: the caller's ROS_DOMAIN_ID if set, else one in
# 1-49 that no other run holds. The hold is an flock on /tmp/affine_nh_domains/run_sim-<id>.lock
# through a descriptor of the calling shell (inherited by the nodes it starts), kept until the last of
# them exits: call it directly, not in $(...), where a subshell would drop the lock. A ROS_DOMAIN_ID
# that another run holds is refused (two runs on one domain mix their messages): the function says
# which run holds it and how to choose another, on stderr, and returns 2. WHAT (e.g. the output
# directory) is written into the lock file, so that a refused run can name the holder; its mtime says
# when a run last took or left the domain (affine_nh_release_domain).
AFFINE_NH_DOMAIN_DIR="${AFFINE_NH_DOMAIN_DIR:-/tmp/affine_nh_domains}"   # as lifecycle.sh and affine_nh_core.outputs

_affine_nh_hold_domain() {  # _affine_nh_hold_domain ID WHAT: 0 this shell now holds ID, 1 held by another run, 3 no lock file
    local file="$AFFINE_NH_DOMAIN_DIR/run_sim-$1.lock" fd
    # the braces keep the 2>/dev/null to this open: on a bare `exec` it would stay for the whole script
    { exec {fd}>>"$file"; } 2>/dev/null || return 3
    if flock -n "$fd"; then
        printf 'pid %s: %s\n' "$$" "$2" >"$file" 2>/dev/null
        return 0
    fi
    exec {fd}>&-
    return 1
}

_affine_nh_free_domain() {  # a domain in 1-49 that no run holds now (a suggestion only), or nothing
    local id fd
    for id in $(seq 1 49); do
        { exec {fd}>>"$AFFINE_NH_DOMAIN_DIR/run_sim-$id.lock"; } 2>/dev/null || continue
        if flock -n "$fd"; then exec {fd}>&-; echo "$id"; return 0; fi
        exec {fd}>&-
    done
}

affine_nh_domains_in_use() {  # the ROS_DOMAIN_IDs in the environment of live processes this user can read
    # (a node started by hand holds no lock: its domain is skipped while a free one without nodes exists)
    grep -zahs '^ROS_DOMAIN_ID=[0-9]*$' /proc/[0-9]*/environ 2>/dev/null | tr '\0' '\n' | sed 's/^ROS_DOMAIN_ID=//' | sort -nu
}

affine_nh_pick_domain() {  # affine_nh_pick_domain NAME [WHAT]: NAME prefixes the messages (run_sim.sh)
    local name="${1:-ros_domain.sh}" what="${2:-${1:-ros_domain.sh}}" id start i pass holder free
    mkdir -p "$AFFINE_NH_DOMAIN_DIR" 2>/dev/null && chmod 1777 "$AFFINE_NH_DOMAIN_DIR" 2>/dev/null
    if [ -n "${ROS_DOMAIN_ID:-}" ]; then
        if ! [[ "$ROS_DOMAIN_ID" =~ ^[0-9]+$ ]] || [ "$ROS_DOMAIN_ID" -gt 232 ]; then
            echo "$name: ROS_DOMAIN_ID must be a number in 0-232 (1-49 are free of Linux's ephemeral ports), got '$ROS_DOMAIN_ID'" >&2
            return 2
        fi
        _affine_nh_hold_domain "$ROS_DOMAIN_ID" "$what"
        case $? in
            0) export ROS_DOMAIN_ID; return 0 ;;
            1)
                holder="$(head -c 300 "$AFFINE_NH_DOMAIN_DIR/run_sim-$ROS_DOMAIN_ID.lock" 2>/dev/null | head -n 1)"
                free="$(_affine_nh_free_domain)"
                echo "$name: ROS_DOMAIN_ID=$ROS_DOMAIN_ID is in use by another run (${holder:-holder unknown}; lock $AFFINE_NH_DOMAIN_DIR/run_sim-$ROS_DOMAIN_ID.lock); two runs on one domain mix their messages. Choose another: unset ROS_DOMAIN_ID (a free domain is then picked), or set a free one${free:+, e.g. ROS_DOMAIN_ID=$free}" >&2
                return 2 ;;
        esac
        export ROS_DOMAIN_ID   # no usable lock file here: run unlocked (the nodes still watch the graph)
        return 0
    fi
    # first a domain no run has held for 30 s (a node killed there leaves endpoints in the graph for
    # about 20 s, which GraphGuard would take for another run's) and no live process names in its
    # environment (a node started by hand), then any free one
    local in_use
    in_use=" $(affine_nh_domains_in_use | tr '\n' ' ') "
    start=$(( RANDOM % 49 ))
    for pass in rested any; do
        for i in $(seq 0 48); do
            id=$(( (start + i) % 49 + 1 ))
            if [ "$pass" = rested ] && { [[ "$in_use" == *" $id "* ]] \
                   || [ -n "$(find "$AFFINE_NH_DOMAIN_DIR/run_sim-$id.lock" -newermt '-30 seconds' 2>/dev/null)" ]; }; then
                continue
            fi
            if _affine_nh_hold_domain "$id" "$what"; then export ROS_DOMAIN_ID=$id; return 0; fi
        done
    done
    echo "$name: every ROS domain in 1-49 is held by another run (locks in $AFFINE_NH_DOMAIN_DIR); set ROS_DOMAIN_ID to a free domain above 49" >&2
    return 2
}

affine_nh_release_domain() {  # at the end of a run: mark when the domain was left (the picker rests it 30 s)
    [ -n "${ROS_DOMAIN_ID:-}" ] && touch "$AFFINE_NH_DOMAIN_DIR/run_sim-$ROS_DOMAIN_ID.lock" 2>/dev/null
    return 0
}
