# shellcheck shell=bash
# Sourced by run_sim.sh and bench_ros.sh:   source scripts/ros_domain.sh; affine_nh_pick_domain
# Exports ROS_DOMAIN_ID: the caller's if set, else one in 1-49 that no other run holds. The hold is
# an flock on /tmp/affine_nh_domains/run_sim-<id>.lock through a descriptor of the calling shell,
# kept until that shell exits (call it directly, not in $(...): a subshell would drop the lock).
affine_nh_pick_domain() {
    [ -n "${ROS_DOMAIN_ID:-}" ] && { export ROS_DOMAIN_ID; return 0; }
    local dir=/tmp/affine_nh_domains id start i fd
    mkdir -p "$dir" 2>/dev/null && chmod 1777 "$dir" 2>/dev/null
    start=$(( RANDOM % 49 ))
    for i in $(seq 0 48); do
        id=$(( (start + i) % 49 + 1 ))
        { exec {fd}>>"$dir/run_sim-$id.lock"; } 2>/dev/null || continue   # (a bare exec 2>/dev/null would silence the caller's stderr for good)
        if flock -n "$fd"; then export ROS_DOMAIN_ID=$id; return 0; fi
        exec {fd}>&-
    done
    export ROS_DOMAIN_ID=$(( RANDOM % 49 + 1 ))   # all 49 held: share one rather than fail
}
