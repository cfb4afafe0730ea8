#!/usr/bin/env bash
# The paper's scenario through ROS 2 nodes: plant_node, trajectory_node, controller_node (three processes,
# or one with --processes one).
#
#   scripts/run_sim.sh [--mode realtime|lockstep] [--duration S] [--config FILE] [--out DIR]
#                      [--set KEY=VALUE ...] [--no-record] [--plant sim|mavlink] [--mavlink-url URL]
#                      [--scheduling auto|off] [--processes one|three]
#
#   --mode      lockstep (default): simulated time, every control period completes
#               plant -> controller -> plant before time advances (deterministic, as fast as the
#               loop allows); realtime: wall clock, controller timer at run.control_rate_hz.
#   --duration  seconds of simulated time (run.duration; default: the configuration's, 20 s)
#   --config    YAML configuration (default config/paper.yaml; with --plant mavlink the file that
#               config/vehicle.yaml names as run_config, config/vessel.yaml: the robust defaults)
#   --out DIR   output directory (default runs/<UTC time>-<mode>/); node logs go to DIR/logs/; one that
#               holds a run already (bag, logs, summary.json) is refused, recording or not
#   --set K=V   a parameter for every node, e.g. --set controller.ks=2 --set plant.m0=0.3
#               (configuration keys plant.*, controller.*, reference.*, run.* and undotted node parameters
#               such as --set state_timeout=0.1 are checked before any node starts: a key no node
#               declares is refused with the nearest valid name; a node without that parameter ignores it)
#   --no-record do not record; by default recorder_node (started before the nodes, stopped after
#               them) writes every topic to DIR/bag/ (MCAP, rosbag2 layout), and scripts/analyze.sh
#               then writes DIR/fig2..fig5 PNGs, DIR/trajectory.png and DIR/summary.json
#   --plant     sim (default): plant_node; mavlink: the MAVLink vehicle bridge stands in its place
#               (realtime, controller at 50 Hz = the telemetry rate, state/reference timeouts 0.2 s;
#               --set overrides), run.duration s after its first state (docs/vehicle-bridge.md)
#   --scheduling auto (default): in realtime mode with the simulated plant, run the nodes under
#               SCHED_FIFO (controller and plant priority 80, trajectory 70) with the controller
#               pinned to the last CPU and the others to the rest, when permitted (root or
#               CAP_SYS_NICE; otherwise it says so and runs normally); off: normal scheduling
#   --processes one: plant, controller and trajectory in one process on one executor (affine_nh_bringup
#               `suite`, log DIR/logs/suite.log), same parameters, same recorder (its own process), same
#               bag, summary and figures, same exit status (a failing node is named); simulated plant
#               only; real-time scheduling then gives the process priority 80 and pins nothing. three:
#               each in its own process (logs DIR/logs/<node>.log). Default: one in lock-step (the same
#               tau sequence, several times faster: docs/interfaces.md), three in realtime, with
#               --plant mavlink and when AFFINE_NH_NODE_HOSTS places nodes (scripts/run_hosts.sh).
#   --mavlink-url URL  the vehicle (default: a vehicle emulator on a free 127.0.0.1 UDP port, started
#               here; with a URL no emulator is started unless it is udpin:127.0.0.1:14650)
#
# controller_node and vehicle_bridge are managed (lifecycle) nodes: once started, one process drives
# them through configure, then activate, and prints one line per node ("[run_sim] controller_node:
# configure -> inactive, activate -> active"); a refused or failed transition fails the run (exit 1).
# During the run: scripts/lifecycle.sh --domain <the ROS_DOMAIN_ID printed below> controller_node
# deactivate|activate|get (docs/interfaces.md, "Lifecycle"); a node shut down (finalized) ends its process and the
# run (exit 1, "was shut down through its lifecycle (finalized) during the run"); rows that stop before
# the duration, or a controller deactivated mid-run, make the data incomplete (exit 1, docs/bags.md), and so does
# a span with no state, reference or control_input: the line names what was missing and the node that published
# none, and points at its log ("run complete" is printed only once the recorded data is found complete).
# Sets itself up on first use (scripts/setup.sh). Nodes start with `ros2 run` when the ros2
# command exists, otherwise with the same executable resolved the way ros2 run does (ament index
# prefix + lib/<package>/). One run per ROS domain: it holds ROS_DOMAIN_ID if set, else a free one in
# 1-49 (flock under /tmp/affine_nh_domains), and refuses a domain another run holds (exit 2); a node of
# another run or a stray node on the suite's topics stops the run (exit 1; docs/interfaces.md). Every
# node it started is stopped on exit, Ctrl-C or SIGTERM, and gets SIGTERM if the script itself is killed
# (kill -9); if a node or the recorder dies the script stops the others and exits 1 naming it. A node that
# does not stop on SIGINT gets SIGTERM, then SIGKILL, 5 s apart ("nodes still running after SIGINT: NAME (pid N)").
# Exit status: 0 run complete, 1 a node failed or the recorded data is incomplete, 2 bad arguments (or a node refused a parameter), 130/143/129/141 SIGINT/TERM/HUP/PIPE
# (each signal but PIPE also one line on stderr: "interrupted (SIGHUP): the nodes were stopped; the bag of the run so far: ...").
# Across separate network hosts: scripts/run_hosts.sh (it sets AFFINE_NH_NODE_HOSTS, see place_on_host).
set -uo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

usage() { sed -n '2,/^set -uo/p' "${BASH_SOURCE[0]}" | grep '^#' | sed 's/^# \{0,1\}//'; }
die_usage() { echo "run_sim.sh: $*" >&2; echo "try: scripts/run_sim.sh --help" >&2; exit 2; }
say() {  # progress on stdout; a write that fails (`> run.log` on a full disk) stops the run, saying so once:
    # its progress and outcome would be lost, a silent run (as `cat > /dev/full`, a failure, exit 1)
    echo "[run_sim] $*" 2>/dev/null && return 0
    local why; { why="$( { echo "[run_sim] $*" >&3; } 2>&1 )"; } 3>&1   # again, to read why (fd 3: stdout)
    [ -n "$why" ] || return 0      # the retry went through (a closed pipe: the PIPE trap acts)
    exec >/dev/null                # the stop's own lines must not fail again
    echo "run_sim.sh: cannot write to stdout: ${why##*write error: }; stopping" >&"${ERR:-2}"
    exit 1
}
# need_value MESSAGE "$@": an option's value is there and is not the next option ("--duration --out D")
need_value() { local msg="$1"; shift; [ $# -ge 2 ] && [ "${2#--}" = "$2" ] || die_usage "$msg${2:+, got '$2'}"; }

# ---- arguments --------------------------------------------------------------------------------
MODE=lockstep
DURATION=""
CONFIG=""
OUT=""
SETS=()
RECORD=1
PLANT=sim
MAVLINK_URL=""
MODE_SET=0
SCHEDULING=auto
PROCESSES=
while [ $# -gt 0 ]; do
    case "$1" in
        --mode) need_value "--mode needs a value" "$@"; MODE="$2"; MODE_SET=1; shift 2 ;;
        --mode=*) MODE="${1#*=}"; MODE_SET=1; shift ;;
        --plant) need_value "--plant needs sim or mavlink" "$@"; PLANT="$2"; shift 2 ;;
        --plant=*) PLANT="${1#*=}"; shift ;;
        --mavlink-url) need_value "--mavlink-url needs a URL" "$@"; MAVLINK_URL="$2"; shift 2 ;;
        --mavlink-url=*) MAVLINK_URL="${1#*=}"; shift ;;
        --duration) need_value "--duration needs a value" "$@"; DURATION="$2"; shift 2 ;;
        --duration=*) DURATION="${1#*=}"; shift ;;
        --config) need_value "--config needs a file" "$@"; CONFIG="$2"; shift 2 ;;
        --config=*) CONFIG="${1#*=}"; shift ;;
        --out) need_value "--out needs a directory" "$@"; OUT="$2"; shift 2 ;;
        --out=*) OUT="${1#*=}"; shift ;;
        --set) need_value "--set needs KEY=VALUE" "$@"; SETS+=("$2"); shift 2 ;;
        --set=*) SETS+=("${1#*=}"); shift ;;
        --no-record) RECORD=0; shift ;;
        --scheduling) need_value "--scheduling needs auto or off" "$@"; SCHEDULING="$2"; shift 2 ;;
        --scheduling=*) SCHEDULING="${1#*=}"; shift ;;
        --processes) need_value "--processes needs three or one" "$@"; PROCESSES="$2"; shift 2 ;;
        --processes=*) PROCESSES="${1#*=}"; shift ;;
        -h|--help) usage; exit 0 ;;
        *) die_usage "unknown argument '$1'" ;;
    esac
done
case "$MODE" in lockstep|realtime) ;; *) die_usage "--mode must be lockstep or realtime, got '$MODE'" ;; esac
case "$PLANT" in sim|mavlink) ;; *) die_usage "--plant must be sim or mavlink, got '$PLANT'" ;; esac
case "$SCHEDULING" in auto|off) ;; *) die_usage "--scheduling must be auto or off, got '$SCHEDULING'" ;; esac
[ -n "$MAVLINK_URL" ] && [ "$PLANT" != mavlink ] && die_usage "--mavlink-url needs --plant mavlink"
case "$PROCESSES" in three|one|"") ;; *) die_usage "--processes must be one or three, got '$PROCESSES'" ;; esac
[ "$PROCESSES" = one ] && [ "$PLANT" = mavlink ] && die_usage "--processes one composes the simulated plant; --plant mavlink runs three processes"
if [ "$PLANT" = mavlink ]; then  # a real vehicle has no simulated time
    [ "$MODE_SET" = 1 ] && [ "$MODE" = lockstep ] && die_usage "--plant mavlink runs in realtime (a vehicle cannot be stepped)"
    MODE=realtime
fi
if [ -z "$PROCESSES" ]; then  # one process where it is faster and the same run (lock-step), else three
    PROCESSES=three
    [ "$MODE" = lockstep ] && [ "$PLANT" = sim ] && [ -z "${AFFINE_NH_NODE_HOSTS:-}" ] && PROCESSES=one
fi
if [ -n "$DURATION" ] && ! [[ "$DURATION" =~ ^[0-9]*\.?[0-9]+([eE][-+]?[0-9]+)?$ ]]; then
    die_usage "--duration must be a positive number of seconds, got '$DURATION'"
fi
if [ "$PLANT" = mavlink ] && [ -z "$CONFIG" ] \
   && ! printf '%s\n' "${SETS[@]+"${SETS[@]}"}" | grep -qE '^(scenario|config_file)='; then
    # a vessel runs the configuration that config/vehicle.yaml names (run_config: the robust defaults of
    # config/vessel.yaml, chosen from scripts/study.sh robustness; docs/vehicle-bridge.md)
    VESSEL_RUN="$(sed -n 's/^run_config: *\([^ #]*\).*/\1/p' "$REPO/config/vehicle.yaml")"
    [ -n "$VESSEL_RUN" ] && CONFIG="$REPO/config/$VESSEL_RUN"
fi
if [ -n "$CONFIG" ]; then
    # absolute (the nodes run elsewhere); whether it is a readable file: the shared check below
    [ -d "$(dirname "$CONFIG")" ] && CONFIG="$(cd "$(dirname "$CONFIG")" && pwd)/$(basename "$CONFIG")"
fi
for kv in "${SETS[@]+"${SETS[@]}"}"; do
    [[ "$kv" =~ ^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*=.+$ ]] \
        || die_usage "--set expects KEY=VALUE (a configuration key such as controller.ks, or a node parameter such as state_timeout), got '$kv'"
done
case "${ROS_AUTOMATIC_DISCOVERY_RANGE:-}" in   # rcl reads any other value as localhost only, in the node logs
    ""|OFF|LOCALHOST|SUBNET|SYSTEM_DEFAULT) ;;
    *) echo "run_sim.sh: ROS_AUTOMATIC_DISCOVERY_RANGE='$ROS_AUTOMATIC_DISCOVERY_RANGE' is not OFF, LOCALHOST, SUBNET or SYSTEM_DEFAULT (rcl would silently discover on localhost only): set one of them, or unset it (LOCALHOST)" >&2; exit 2 ;;
esac
if [ -n "${RMW_IMPLEMENTATION:-}" ]; then  # a missing RMW fails rclpy's import: say so, not "setup.sh failed"
    RMWS="$(source "$REPO/scripts/env.sh" >/dev/null 2>&1; IFS=:; for d in ${AMENT_PREFIX_PATH:-}; do
        ls "$d/share/ament_index/resource_index/rmw_typesupport" 2>/dev/null; done | grep -vx rmw_implementation | sort -u | tr '\n' ' ')"
    if [ -n "$RMWS" ] && ! [[ " $RMWS" == *" $RMW_IMPLEMENTATION "* ]]; then
        echo "run_sim.sh: RMW_IMPLEMENTATION=$RMW_IMPLEMENTATION is not installed (installed: ${RMWS% }): unset it" >&2; exit 2
    fi
fi
[ -n "$OUT" ] || OUT="$REPO/runs/$(date -u +%Y%m%dT%H%M%SZ)-$MODE$([ "$PLANT" = mavlink ] && echo -mavlink)"
# shellcheck disable=SC1091
source "$REPO/scripts/ros_domain.sh"
# One run per output directory, refused before it is touched: an flock on a file named after the absolute
# path, through a descriptor the nodes inherit (held until the last of them exits, like the domain's).
OUT_LOCK="$AFFINE_NH_DOMAIN_DIR/out-$(realpath -m -- "$OUT" | sha1sum | cut -c1-16).lock"
mkdir -p "$AFFINE_NH_DOMAIN_DIR" 2>/dev/null && chmod 1777 "$AFFINE_NH_DOMAIN_DIR" 2>/dev/null
if { exec {OUT_FD}>>"$OUT_LOCK"; } 2>/dev/null; then
    if ! flock -n "$OUT_FD"; then
        sleep 0.2   # the holder writes its pid right after taking the lock
        echo "run_sim.sh: --out $OUT is being written by another run ($(head -c 300 "$OUT_LOCK" | head -n 1)); wait for it to end, or choose another --out" >&2
        exit 2
    fi
    printf 'pid %s: run_sim.sh --out %s\n' "$$" "$(realpath -m -- "$OUT")" >"$OUT_LOCK" 2>/dev/null
fi
HELD_RUN=""   # what of an earlier run the --out holds: a run never writes into another's (logs and figures included)
for f in bag logs summary.json timeseries.npz robustness.json; do [ -e "$OUT/$f" ] && HELD_RUN+="${HELD_RUN:+, }$f"; done
if [ -n "$HELD_RUN" ]; then
    echo "run_sim.sh: --out $OUT holds a run already ($HELD_RUN); a run never overwrites another's: choose another --out or remove it" >&2; exit 2
fi
[ -e "$OUT" ] && [ ! -d "$OUT" ] && { echo "run_sim.sh: --out $OUT: exists and is not a directory" >&2; exit 2; }

# One run per ROS domain: hold ROS_DOMAIN_ID (the caller's, or a free one in 1-49) until the last node exits.
affine_nh_pick_domain run_sim.sh "run_sim.sh --out $OUT" || exit 2

mkdir -p "$OUT/logs" 2>/dev/null || { echo "run_sim.sh: --out $OUT: cannot create the directory $OUT/logs (a missing permission or a read-only file system?)" >&2; exit 2; }
OUT="$(cd "$OUT" && pwd)"
LOG_DIR="$OUT/logs"

# ---- environment ------------------------------------------------------------------------------
env_ok() {
    # shellcheck disable=SC1091
    source "$REPO/scripts/env.sh" >/dev/null 2>&1 \
        && python -c 'import rclpy, affine_nh_msgs.msg, affine_nh_ros, affine_nh_controller, affine_nh_sim' >/dev/null 2>&1
}
if ! env_ok; then
    say "environment not built yet: running scripts/setup.sh"
    # (a failed setup leaves no empty run directory: it would be refused as "holds a run already")
    bash "$REPO/scripts/setup.sh" || { rc=$?; rmdir "$LOG_DIR" "$OUT" 2>/dev/null
        case "$rc" in 130|143) echo "run_sim.sh: interrupted (SIG$([ "$rc" = 130 ] && echo INT || echo TERM)) during scripts/setup.sh; nothing was run" >&2; exit "$rc" ;; esac
        echo "run_sim.sh: scripts/setup.sh failed" >&2; [ "$rc" = 2 ] && exit 2; exit 1; }
    env_ok || { echo "run_sim.sh: the environment does not import after setup (see above)" >&2; rmdir "$LOG_DIR" "$OUT" 2>/dev/null; exit 1; }
fi
# Check --config and the keys of --set before any node starts (ROS would silently ignore a misspelt
# parameter): configuration keys (plant.*, controller.*, reference.*, run.*) with affine_nh_core,
# undotted node parameters against affine_nh_ros.parameters.NODE_PARAMETERS, mavlink.* and vehicle.*
# against parameters.yaml's sections (the vehicle bridge's); the values of all of them against the schema's
# type, range and choices (the nodes check the same at start-up).
if [ "$PLANT" = mavlink ]; then RUN_NODES=vehicle_bridge,controller_node,trajectory_node
else RUN_NODES=plant_node,controller_node,trajectory_node; fi
# (its one output line, the run's duration, goes to a file: python stays a direct child, so Ctrl-C ends the script)
MAVLINK_RATE=50.0   # --plant mavlink: the controller's rate, the telemetry rate (before --set, which overrides it)
RECORD="$RECORD" PLANT="$PLANT" MAVLINK_RATE="$MAVLINK_RATE" python - "$CONFIG" "$DURATION" "$REPO/config/paper.yaml" "$RUN_NODES" "${SETS[@]+"${SETS[@]}"}" <<'PYEOF' \
    >"$LOG_DIR/.run_duration" || { rm -f "$LOG_DIR/.run_duration"; rmdir "$LOG_DIR" "$OUT" 2>/dev/null; exit 2; }   # leave no empty run directory behind
import signal; signal.signal(signal.SIGINT, signal.SIG_DFL)   # Ctrl-C here: exit 130 quietly, no traceback
import os, sys
from affine_nh_ros.parameters import NODE_PARAMETER_SECTIONS, check_parameter_key, check_parameter_value
from affine_nh_core.config import SECTIONS, ConfigError, load_config
from affine_nh_core.resources import check_run_size
config, duration, default_config, nodes, sets = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5:]
overrides, scenario = {}, None
for kv in sets:
    key, value = kv.split("=", 1)
    head = key.split(".", 1)[0]
    problem = check_parameter_key(key, nodes.split(",")) or check_parameter_value(key, value)
    if problem:
        sys.exit(f"run_sim.sh: --set {kv}: {problem}")
    if key == "scenario":
        scenario = value
    elif key == "config_file":
        config = value
    elif "." in key and head in SECTIONS:
        overrides[key] = value
    elif "." in key and head not in NODE_PARAMETER_SECTIONS:
        sys.exit(f"run_sim.sh: --set {kv}: unknown section '{head}' (configuration sections: "
                 f"{', '.join(SECTIONS)}; node parameters: {', '.join(s + '.*' for s in NODE_PARAMETER_SECTIONS)} "
                 "or undotted names such as state_timeout)")
if duration:
    overrides["run.duration"] = duration
try:
    if config:  # the shared check of an input file (a FIFO or directory is refused, never read)
        from affine_nh_core.inputs import check_input_file
        check_input_file(config, "--config")
except ConfigError as exc:
    sys.exit(f"run_sim.sh: {exc}")
try:
    cfg = load_config(config or (None if scenario else default_config), overrides, scenario=scenario)
    check_run_size(cfg, "analysis" if os.environ["RECORD"] == "1" else None)  # the bag is analysed in memory
except ConfigError as exc:
    sys.exit(f"run_sim.sh: {'--config ' + config + ': ' if config else ''}{exc}")
rate = float(os.environ["MAVLINK_RATE"]) if os.environ["PLANT"] == "mavlink" and "run.control_rate_hz" not in overrides \
    else cfg.run.control_rate_hz
# the recorder writes them into the bag (analysis: does the data cover the run, its rate, which scenario was it?)
print(cfg.run.duration, rate, cfg.scenario)
PYEOF
read -r RUN_DURATION RUN_RATE RUN_SCENARIO <<<"$(tail -n 1 "$LOG_DIR/.run_duration")"; rm -f "$LOG_DIR/.run_duration"
if [ "$PLANT" = mavlink ] && [ -n "$MAVLINK_URL" ]; then  # a URL that can never work: exit 2 before any node
    python -c 'import sys; from affine_nh_sim.mavlink_bridge import BridgeSettings
try: BridgeSettings(url=sys.argv[1]).validate()
except ValueError as exc: sys.exit(f"run_sim.sh: --mavlink-url: {exc}")' "$MAVLINK_URL" \
        || { rmdir "$LOG_DIR" "$OUT" 2>/dev/null; exit 2; }
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export PYTHONUNBUFFERED=1
export RCUTILS_LOGGING_BUFFERED_STREAM=0
export ROS_LOG_DIR="$LOG_DIR/ros"   # rcl's own per-process log files

# From here the script's own messages go to ERR (the caller's stderr); fd 2 is /dev/null, so that
# bash's job notices ("line N: PID Killed ...") for a node that died do not interleave: report_exit says it.
exec {ERR}>&2 2>/dev/null
# ---- starting and stopping nodes --------------------------------------------------------------
NODE_PIDS=()      # one process group per node (setsid), group id = pid
# Each node gets SIGTERM when this script dies, even by SIGKILL (PR_SET_PDEATHSIG, util-linux setpriv): the
# nodes stop cleanly, the recorder finalises the bag, and the domain lock goes with the last of them.
DIE_WITH_RUN=(); setpriv --pdeathsig TERM true 2>/dev/null && DIE_WITH_RUN=(setpriv --pdeathsig TERM)
NODE_LABELS=()
STOPPING=0
TICKER=""

node_command() {  # node_command PACKAGE EXECUTABLE: fill CMD with what `ros2 run` would run
    local pkg="$1" exe="$2" prefix
    if command -v ros2 >/dev/null 2>&1; then
        CMD=(ros2 run "$pkg" "$exe")
        return 0
    fi
    prefix="$(python -c 'import sys; from ament_index_python.packages import get_package_prefix; print(get_package_prefix(sys.argv[1]))' "$pkg" 2>/dev/null)" \
        || { echo "run_sim.sh: package $pkg is not in the ament index (run scripts/setup.sh)" >&"$ERR"; return 1; }
    [ -x "$prefix/lib/$pkg/$exe" ] || { echo "run_sim.sh: no executable $prefix/lib/$pkg/$exe" >&"$ERR"; return 1; }
    CMD=("$prefix/lib/$pkg/$exe")
}

place_on_host() {  # place_on_host EXECUTABLE: prefix CMD with `ip netns exec` when AFFINE_NH_NODE_HOSTS places it
    local place host="" ns
    for place in ${AFFINE_NH_NODE_HOSTS:-}; do [ "${place%%=*}" = "$1" ] && host="${place#*=}"; done
    [ -n "$host" ] || return 0
    ns="${AFFINE_NH_HOSTS_PREFIX:-anh-}$host"
    ip netns list 2>/dev/null | awk '{print $1}' | grep -qxF "$ns" \
        || { echo "run_sim.sh: $1 is placed on host '$host', but no network namespace $ns exists (scripts/hosts.sh up $host)" >&"$ERR"; return 1; }
    CMD=(ip netns exec "$ns" "${CMD[@]}")
}

start_node() {  # start_node LABEL PACKAGE EXECUTABLE [ARG ...]: own process group, log in $LOG_DIR
    local label="$1" pkg="$2" exe="$3"
    shift 3
    node_command "$pkg" "$exe" || return 1
    place_on_host "$exe" || return 1
    setsid "${DIE_WITH_RUN[@]}" "${CMD[@]}" "$@" >"$LOG_DIR/$label.log" 2>&1 </dev/null &
    NODE_PIDS+=("$!")
    NODE_LABELS+=("$label")
    say "started $label (pid $!): ${CMD[*]} $*"
}

group_alive() {  # any live (non-zombie) process in process group $1 (or $1 itself, before its setsid)
    ps -o stat= -g "$1" 2>/dev/null | grep -qv '^Z' || ps -o stat= -p "$1" 2>/dev/null | grep -qv '^Z'
}
signal_group() {  # signal_group SIG PID: the node's process group, or the node itself if setsid has not run yet
    kill "-$1" -- "-$2" 2>/dev/null || kill "-$1" "$2" 2>/dev/null
}

stop_nodes() {  # the nodes, then the vehicle emulator (it must still get the bridge's neutral command and disarm)
    local i nodes=() vehicle=()
    STOPPING=1
    # no `wait` on the ticker here: in a trap that interrupted `wait -n` it can block on every child (the nodes)
    [ -n "$TICKER" ] && kill "$TICKER" 2>/dev/null
    for i in "${!NODE_PIDS[@]}"; do
        if [ "${NODE_LABELS[$i]}" = vehicle_emulator ]; then vehicle+=("${NODE_PIDS[$i]}"); else nodes+=("${NODE_PIDS[$i]}"); fi
    done
    stop_groups "${nodes[@]+"${nodes[@]}"}"
    stop_groups "${vehicle[@]+"${vehicle[@]}"}"
    for i in "${NODE_PIDS[@]+"${NODE_PIDS[@]}"}"; do wait "$i" 2>/dev/null; done
}
stop_groups() {  # stop_groups PID...: SIGINT each group (clean rclpy shutdown), then SIGTERM, then SIGKILL
    local sig pid i alive running
    for sig in INT TERM KILL; do
        alive=0
        for pid in "$@"; do
            if group_alive "$pid"; then signal_group "$sig" "$pid"; alive=1; fi
        done
        [ "$alive" = 1 ] || break
        for i in $(seq 1 50); do   # up to 5 s per signal
            alive=0; running=""   # the nodes found running at the last look: named when escalating
            for pid in "$@"; do group_alive "$pid" && { alive=1; running+="${running:+, }$(label_of "$pid") (pid $pid)"; }; done
            [ "$alive" = 1 ] || break
            sleep 0.1
        done
        [ "$alive" = 1 ] || break
        [ "$sig" = KILL ] || say "nodes still running after SIG$sig: $running; escalating"
    done
}

LIFECYCLE_PID=""
LIFECYCLE_RC=""   # its status once reaped: a pid waited for twice may give 127 (bash forgets it after a bare `wait`)
start_lifecycle() {  # configure, then activate, the managed nodes, in one background process
    local managed=controller_node
    [ "$PLANT" = mavlink ] && managed+=,vehicle_bridge
    CMD=(python -m affine_nh_ros.lifecycle --prefix "[run_sim] " --timeout 60 "$managed" configure activate)
    place_on_host controller_node || exit 1     # on the controller's network host (run_hosts.sh), to see it
    "${CMD[@]}" >"$LOG_DIR/lifecycle.log" 2>"$LOG_DIR/lifecycle.err" </dev/null &
    LIFECYCLE_PID=$!
}
lifecycle_failed() {  # the transitions' process ended with a failure: report it and stop the run (exit 1)
    sleep 0.2; fail_if_a_node_died    # a node that died is the better explanation (it exits naming it)
    echo "run_sim.sh: lifecycle transitions failed (exit $1):" >&"$ERR"
    sed 's/^/  | /' "$LOG_DIR/lifecycle.err" >&"$ERR"
    stop_nodes
    stop_recorder
    say "failed before the run started; the nodes were stopped; logs in $LOG_DIR"
    exit 1
}
check_lifecycle() {  # while waiting for something else: a failed transition fails the run at once
    local rc
    [ -n "$LIFECYCLE_PID" ] || return 0
    kill -0 "$LIFECYCLE_PID" 2>/dev/null && return 0
    wait "$LIFECYCLE_PID"; rc=$?
    LIFECYCLE_PID=""; LIFECYCLE_RC=$rc     # finish_lifecycle prints its lines
    [ "$rc" = 0 ] && return 0
    lifecycle_failed "$rc"
}
finish_lifecycle() {  # wait for the transitions; print them (one line per node); a refused or failed one fails the run
    local rc="$LIFECYCLE_RC"
    if [ -n "$LIFECYCLE_PID" ]; then
        while kill -0 "$LIFECYCLE_PID" 2>/dev/null; do fail_if_a_node_died; sleep 0.1; done
        wait "$LIFECYCLE_PID"; rc=$?
        LIFECYCLE_PID=""
    fi
    [ -n "$rc" ] || return 0
    LIFECYCLE_RC=""
    cat "$LOG_DIR/lifecycle.log"
    [ "$rc" = 0 ] && return 0
    lifecycle_failed "$rc"
}

RECORDER_PID=""
ANALYZE_PID=""    # the final analysis, while it runs
ANALYSIS=""       # running, then done: a signal then finds the bag complete
stop_recorder() {  # after the nodes: SIGINT (then SIGTERM) finalises the bag (summary, index, metadata.yaml)
    local i
    [ -n "$RECORDER_PID" ] || return 0
    signal_group INT "$RECORDER_PID"
    for i in $(seq 1 300); do
        group_alive "$RECORDER_PID" || break
        # a SIGINT that came before the recorder's handler was lost (a background job starts with SIGINT ignored)
        [ "$i" = 50 ] && signal_group TERM "$RECORDER_PID"
        sleep 0.1
    done
    group_alive "$RECORDER_PID" && { say "recorder still running after 30 s; SIGKILL (scripts/bag.sh repair can complete the bag)"; signal_group KILL "$RECORDER_PID"; }
    wait "$RECORDER_PID" 2>/dev/null
    RECORDER_RC=$?
    RECORDER_PID=""
}
stop_analysis() {  # SIGTERM (SIGCONT if it was stopped), SIGKILL after 5 s; bounded, never a bare wait
    local i
    signal_group TERM "$ANALYZE_PID"; signal_group CONT "$ANALYZE_PID"
    for i in $(seq 1 50); do group_alive "$ANALYZE_PID" || break; sleep 0.1; done
    signal_group KILL "$ANALYZE_PID"
    wait "$ANALYZE_PID" 2>/dev/null
    ANALYZE_PID=""
}
on_exit() { [ -n "$LIFECYCLE_PID" ] && kill "$LIFECYCLE_PID" 2>/dev/null; [ -n "$ANALYZE_PID" ] && signal_group KILL "$ANALYZE_PID"; [ "$STOPPING" = 1 ] || stop_nodes; stop_recorder; affine_nh_release_domain; }
on_signal() {
    # a second Ctrl-C while stopping must not end the script before the nodes (stop_nodes is bounded: ~15 s)
    trap 'say "already stopping the nodes (at most ~15 s)"' INT TERM HUP
    trap '' PIPE                          # a closed stdout/stderr must not end the script before the nodes
    [ "$1" = PIPE ] && exec >/dev/null    # stdout went away (run_sim.sh | head): stop quietly
    say "interrupted (SIG$1): stopping the nodes"
    [ -n "$LIFECYCLE_PID" ] && kill "$LIFECYCLE_PID" 2>/dev/null
    stop_nodes
    stop_recorder
    say "stopped; logs in $LOG_DIR"
    if [ -n "$ANALYSIS" ]; then  # the recorder finalised the bag before the analysis began
        local figures="so are the figures and $OUT/summary.json (the analysis had ended)"
        [ "$ANALYSIS" = running ] && { stop_analysis
            figures="the figures are not (the analysis was stopped: scripts/analyze.sh $OUT/bag --out $OUT makes them)"; }
        echo "run_sim.sh: interrupted (SIG$1) during the analysis: the bag $OUT/bag is complete; $figures" >&"$ERR"
    elif [ "$RECORD" = 1 ] && [ -d "$OUT/bag" ]; then
        grep -hE "bag finalised" "$LOG_DIR/recorder_node.log" 2>/dev/null | sed 's/^\[[A-Z]*\] \[[0-9.]*\] \[[^]]*\]: /  recorder: /'
        say "bag of the run so far: $OUT/bag   (plot it: scripts/analyze.sh $OUT/bag)"
        [ "$1" = PIPE ] || echo "run_sim.sh: interrupted (SIG$1): the nodes were stopped; the bag of the run so far: $OUT/bag (plot it: scripts/analyze.sh $OUT/bag)" >&"${ERR:-2}"
    elif [ "$1" != PIPE ]; then   # the outcome on stderr too, as every failure's (a log of stderr showed nothing)
        echo "run_sim.sh: interrupted (SIG$1): the nodes were stopped; logs in $LOG_DIR" >&"${ERR:-2}"
    fi
    case "$1" in INT) exit 130 ;; HUP) exit 129 ;; PIPE) exit 141 ;; esac
    exit 143
}
trap on_exit EXIT
trap 'on_signal INT' INT
trap 'on_signal TERM' TERM
trap 'on_signal HUP' HUP
trap 'on_signal PIPE' PIPE

label_of() { local i; for i in "${!NODE_PIDS[@]}"; do [ "${NODE_PIDS[$i]}" = "$1" ] && echo "${NODE_LABELS[$i]}"; done; }
status_text() {  # status_text RC: "status 1", "status 137 (killed by SIGKILL)"
    local text="status $1"
    [ "$1" -gt 128 ] 2>/dev/null && text+=" (killed by SIG$(kill -l "$(($1 - 128))" 2>/dev/null || echo "?"))"
    echo "$text"
}
report_exit() {  # report_exit LABEL PID RC: which node ended, with what status, and its last log lines
    local who="$1" where=""
    if [ "$1" = suite ]; then  # the composed process names the node that ended it (affine_nh_ros.executor.run_nodes)
        who="$(grep -oE '^[a-z_]+: (ended the run|failed:|cannot start:)' "$LOG_DIR/suite.log" 2>/dev/null | tail -n 1 | cut -d: -f1)"
        who="${who:-a node}"; where=", suite process"
    fi
    if grep -qE "\[([^]]*\.)?$who\]: shut down through its lifecycle \(finalized\)" "$LOG_DIR/$1.log" 2>/dev/null; then
        # a managed node ends its process once finalized (scripts/lifecycle.sh NODE shutdown): that is the cause
        echo "run_sim.sh: $who was shut down through its lifecycle (finalized) during the run; it can never act" \
             "again, so its process ended (pid ${2:-?}$where, $(status_text "$3")); last lines of $LOG_DIR/$1.log:" >&"$ERR"
    else
    local cause   # the plant's lock-step answer timeout, when the controller said it waits for a reference
    cause="$(grep -m1 -oE 'no reference from trajectory_node for t = [0-9.]+ s' "$LOG_DIR/$1.log" 2>/dev/null)"
    local foreign   # the graph guard's finding (affine_nh_ros.graph_guard): the cause, in the first line
    foreign="$(grep -m1 -oE 'foreign (publisher|subscriber|node) on [^ ]+ [^(]*' "$LOG_DIR/$1.log" 2>/dev/null | sed 's/ *$//')"
    echo "run_sim.sh: $who (pid ${2:-?}$where) exited with $(status_text "$3")${cause:+: $cause, so controller_node could not answer (see $LOG_DIR/trajectory_node.log)}${foreign:+: it stopped the run for mixed data, $foreign}; last lines of $LOG_DIR/$1.log:" >&"$ERR"
    fi
    tail -n 15 "$LOG_DIR/$1.log" | sed 's/^/  | /' >&"$ERR"
}
report_recorder_exit() {  # report_recorder_exit RC: the recorder ended before the run did (the bag is cut short)
    local cause   # a file-system error of the writer, named in the first line (the log's tail quotes it too)
    cause="$(grep -m1 -oE 'No space left on device|Disk quota exceeded|Read-only file system|Input/output error' \
             "$LOG_DIR/recorder_node.log" 2>/dev/null)"
    echo "run_sim.sh: recorder_node (pid $RECORDER_PID) exited with $(status_text "$1")${cause:+ (writing the bag: $cause)} before the run ended: the bag" \
         "$OUT/bag holds only what was written until then; the run was stopped. Recover the complete chunks:" \
         "scripts/bag.sh repair $OUT/bag   (log: $LOG_DIR/recorder_node.log)" >&"$ERR"
    tail -n 5 "$LOG_DIR/recorder_node.log" | sed 's/^/  | /' >&"$ERR"
    RECORDER_PID=""
}
mark_mixed_bag() {  # the graph guard stopped the run: say so in the bag (bag.sh info shows it, analyze.sh refuses it)
    local reason
    [ "$RECORD" = 1 ] && [ -f "$OUT/bag/metadata.yaml" ] || return 0
    reason="$(grep -m1 -hoE 'foreign (publisher|subscription|node) on .*' "$LOG_DIR/trajectory_node.log" "$LOG_DIR/suite.log" 2>/dev/null)"
    [ -n "$reason" ] || return 0
    python -c 'import sys; from affine_nh_bag.bagfile import mark_mixed; mark_mixed(sys.argv[1], sys.argv[2])' \
        "$OUT/bag" "${reason%%. Another run*}" 2>&"$ERR" \
        && say "the bag $OUT/bag is marked as mixed data (scripts/bag.sh info shows why; scripts/analyze.sh refuses it)"
}
fail_if_a_node_died() {  # while waiting before the run: a node that already ended fails the run at once
    local i rc
    if [ -n "$RECORDER_PID" ] && ! group_alive "$RECORDER_PID"; then
        wait "$RECORDER_PID" 2>/dev/null; rc=$?
        report_recorder_exit "$rc"
        stop_nodes
        say "failed before the run started; the other nodes were stopped; logs in $LOG_DIR"
        exit 1
    fi
    for i in "${!NODE_PIDS[@]}"; do
        group_alive "${NODE_PIDS[$i]}" && continue
        wait "${NODE_PIDS[$i]}" 2>/dev/null; rc=$?
        report_exit "${NODE_LABELS[$i]}" "${NODE_PIDS[$i]}" "$rc"
        stop_nodes
        stop_recorder
        mark_mixed_bag
        say "failed before the run started; the other nodes were stopped; logs in $LOG_DIR"
        [ "$rc" = 2 ] && exit 2     # the node refused a parameter (run_node: "cannot start"): bad input
        exit 1
    done
}

# ---- the run ----------------------------------------------------------------------------------
PARAMS=(-p "mode:=$MODE")
[ -n "$CONFIG" ] && PARAMS+=(-p "config_file:=$CONFIG")
[ -n "$DURATION" ] && PARAMS+=(-p "run.duration:=$DURATION")
if [ "$PLANT" = mavlink ]; then  # defaults for a 50 Hz telemetry link (before --set, which overrides them)
    PARAMS+=(-p "run.control_rate_hz:=$MAVLINK_RATE" -p state_timeout:=0.2 -p reference_timeout:=0.2 -p trigger:=state)
fi
for kv in "${SETS[@]+"${SETS[@]}"}"; do PARAMS+=(-p "${kv%%=*}:=${kv#*=}"); done

say "mode $MODE, processes $PROCESSES, ROS_DOMAIN_ID=$ROS_DOMAIN_ID, output $OUT"
if [ "$RECORD" = 1 ]; then
    node_command affine_nh_bag_nodes recorder_node || exit 1
    place_on_host recorder_node || exit 1
    setsid "${DIE_WITH_RUN[@]}" "${CMD[@]}" --ros-args -p "output:=$OUT/bag" -p suite:=true -p "run_duration:=$RUN_DURATION" \
        -p "run_control_rate:=$RUN_RATE" -p "run_scenario:=$RUN_SCENARIO" >"$LOG_DIR/recorder_node.log" 2>&1 </dev/null &
    RECORDER_PID=$!
    say "started recorder_node (pid $RECORDER_PID): bag $OUT/bag"
    for i in $(seq 1 300); do grep -q "recording to" "$LOG_DIR/recorder_node.log" 2>/dev/null && break
        group_alive "$RECORDER_PID" || break; sleep 0.1; done
    grep -q "recording to" "$LOG_DIR/recorder_node.log" 2>/dev/null \
        || { echo "run_sim.sh: recorder_node did not start; last lines of $LOG_DIR/recorder_node.log:" >&"$ERR"
             tail -n 15 "$LOG_DIR/recorder_node.log" | sed 's/^/  | /' >&"$ERR"; exit 1; }
fi
# real-time scheduling (affine_nh_ros.scheduling.apply_scheduling): realtime mode, simulated plant, when permitted
SCHED=0
if [ "$SCHEDULING" = auto ] && [ "$MODE" = realtime ] && [ "$PLANT" = sim ]; then
    if why=$(python -c 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))' 2>&1); then
        SCHED=1
        CPUS=$(python -c 'import os; print(",".join(map(str, sorted(os.sched_getaffinity(0)))))')
        LAST_CPU="${CPUS##*,}"; OTHER_CPUS="${CPUS%,*}"
        if [ "$PROCESSES" = one ]; then   # start_suite: one process, one priority, not pinned
            say "scheduling: SCHED_FIFO priority 80 for the one process (its three nodes share one executor; no CPU pinning)"
        else
            say "scheduling: SCHED_FIFO (controller, plant 80; trajectory 70); controller on CPU $LAST_CPU, the others on CPU(s) $OTHER_CPUS"
        fi
    else
        say "scheduling: normal (SCHED_FIFO not permitted here: ${why##*$'\n'})"
    fi
fi
sched_args() {  # sched_args NODE: the scheduling parameters of that node (none when SCHED=0)
    [ "$SCHED" = 1 ] || return 0
    local priority=80 cpus="$OTHER_CPUS"
    [ "$1" = trajectory_node ] && priority=70
    [ "$1" = controller_node ] && cpus="$LAST_CPU"
    [ "$CPUS" = "$LAST_CPU" ] && cpus=""     # one CPU: no pinning
    echo "-p realtime_priority:=$priority${cpus:+ -p cpu_affinity:=$cpus}"
}
start_suite() {  # --processes one: plant, controller and trajectory in one process (the plant waits for the recorder itself)
    local sched=""
    [ "$SCHED" = 1 ] && sched="-p realtime_priority:=80"
    PLANT_LABEL=suite
    # shellcheck disable=SC2086  # $sched: words without spaces inside them
    start_node suite affine_nh_bringup suite --ros-args "${PARAMS[@]}" $sched \
        -p "run_nodes:=$RUN_NODES$([ "$RECORD" = 1 ] && echo ,recorder)" $([ "$RECORD" = 1 ] && echo "-p wait_for_recorder:=true") || return 1
    PLANT_PID="${NODE_PIDS[-1]}"
}
# shellcheck disable=SC2046
# realtime: t = 0 once trajectory_node's subscription to state matched too (its reference starts at the first state
# it receives; one that matched 0.4-1.3 s after the plant started, on a loaded machine, left the run without reference
# for that long, and its reference began that late); the plant starts without it 10 s after the controller, saying so
start_plant() { start_node plant_node affine_nh_sim plant_node --ros-args "${PARAMS[@]}" $(sched_args plant_node) \
    $([ "$MODE" = realtime ] && echo "-p wait_for_trajectory:=true"); }
start_vehicle_bridge() {  # the bridge in the plant's place (started with the controller: both are managed)
    local url="$MAVLINK_URL" port
    if [ -z "$url" ]; then
        port="$(python -c 'import random, socket
ports = list(range(14600, 14700)); random.shuffle(ports)
for p in ports:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", p)); print(p); break
    except OSError: pass
    finally: s.close()')" || return 1
        url="udpin:127.0.0.1:$port"
    fi
    EMULATOR_URL=""
    BRIDGE_URL="$url"
    [ "$url" = "udpin:127.0.0.1:${port:-14650}" ] && EMULATOR_URL="udpout:127.0.0.1:${port:-14650}"
    PLANT_LABEL=vehicle_bridge
    start_node vehicle_bridge affine_nh_sim vehicle_bridge --ros-args "${PARAMS[@]}" \
        -p "mavlink.url:=$url" -p stop_at_duration:=true || return 1
    PLANT_PID="${NODE_PIDS[-1]}"
}
start_emulator() {  # once the configured bridge has opened the link: (local default) the emulator behind it
    local emulator_url="$EMULATOR_URL" i
    # until the URL is open, or cannot be opened now (the bridge retries; the wait loop shows its warnings)
    for i in $(seq 1 300); do grep -qE "MAVLink connection opened|retrying every" "$LOG_DIR/vehicle_bridge.log" 2>/dev/null && break
        group_alive "$PLANT_PID" || break; sleep 0.1; done
    group_alive "$PLANT_PID" || return 0   # it refused its parameters: the wait below reports it (exit 2)
    if [ -n "$emulator_url" ]; then
        sleep 2   # DDS discovery among bridge, controller and trajectory before the first state
        # the controller computes once per new state (trigger:=state), whatever the telemetry phase
        setsid "${DIE_WITH_RUN[@]}" bash "$REPO/scripts/vehicle_emulator.sh" --url "$emulator_url" ${CONFIG:+--config "$CONFIG"} \
            --record "$OUT/vehicle_emulator.jsonl" >"$LOG_DIR/vehicle_emulator.log" 2>&1 </dev/null &
        NODE_PIDS+=("$!")
        NODE_LABELS+=(vehicle_emulator)
        say "started vehicle_emulator (pid $!): MAVLink $emulator_url, true state in $OUT/vehicle_emulator.jsonl"
    else
        say "no emulator: the bridge waits for the vehicle at $BRIDGE_URL"
    fi
}
if [ "$PROCESSES" = one ]; then   # the managed controller_node lives in the suite process
    start_suite || exit 1
    start_lifecycle
    finish_lifecycle
else
# shellcheck disable=SC2046  # sched_args prints words without spaces inside them
start_node controller_node affine_nh_controller controller_node --ros-args "${PARAMS[@]}" $(sched_args controller_node) || exit 1
# shellcheck disable=SC2046
start_node trajectory_node affine_nh_controller trajectory_node --ros-args "${PARAMS[@]}" $(sched_args trajectory_node) \
    -p "run_nodes:=$RUN_NODES$([ "$RECORD" = 1 ] && echo ,recorder)" || exit 1   # GraphGuard: no foreign endpoint
PLANT_LABEL=plant_node
if [ "$PLANT" = mavlink ]; then
    start_vehicle_bridge || exit 1
fi
# the managed nodes (controller_node; vehicle_bridge) are unconfigured until told: configure, then activate.
# Lock-step: before the plant. Realtime: beside it (the plant waits for the configured controller):
# a plant started 1-2 s after the others under SCHED_FIFO was measured to get the controller its
# references 2-3 s late (a realtime run that starts without reference).
start_lifecycle
[ "$MODE" = lockstep ] && finish_lifecycle
if [ "$RECORD" = 1 ]; then  # the plant starts time only once the recorder has every publisher
    for i in $(seq 1 600); do
        n=0; for t in control_input controller_status reference; do
            grep -q "matched /affine_nh/$t: [1-9]" "$LOG_DIR/recorder_node.log" 2>/dev/null && n=$((n + 1)); done
        [ "$n" = 3 ] && break
        [ "$MODE" = realtime ] && grep -q "matched /affine_nh/control_input: [1-9]" "$LOG_DIR/recorder_node.log" && break
        fail_if_a_node_died
        check_lifecycle
        sleep 0.1
    done
    [ "$i" = 600 ] && say "recorder has not matched the controller and trajectory after 60 s; starting anyway"
    PARAMS+=(-p wait_for_recorder:=true)
fi
if [ "$MODE" = realtime ] && [ "$PLANT" = sim ]; then
    # realtime t = 0 only once trajectory_node is built (its last start-up line): the plant does not wait for a
    # reference itself, and one delayed at its start (SIGSTOP, a loaded machine) gave a run with no reference
    for i in $(seq 1 600); do grep -q "samples over" "$LOG_DIR/trajectory_node.log" 2>/dev/null && break
        fail_if_a_node_died; check_lifecycle; sleep 0.1; done
    [ "$i" = 600 ] && say "trajectory_node has not started after 60 s (see $LOG_DIR/trajectory_node.log); starting anyway"
fi
if [ "$PLANT" = mavlink ]; then
    start_emulator || exit 1
else
    start_plant || exit 1
    PLANT_PID="${NODE_PIDS[-1]}"
fi
finish_lifecycle
fi   # --processes three

# Wait for the plant to finish the run (it exits 0 at run.duration); any other exit is a failure.
shown=0
show_progress() {  # the plant's new progress lines
    local n
    n=$(wc -l <"$LOG_DIR/$PLANT_LABEL.log" 2>/dev/null || echo 0)
    if [ "$n" -gt "$shown" ]; then
        if [ "$PLANT_LABEL" = suite ]; then  # the plant's progress, every node's warnings, each named
            sed -n "$((shown + 1)),${n}p" "$LOG_DIR/suite.log" | grep -E '\[([^]]*\.)?plant_node\]: .*(t = |run complete)|WARN|ERROR' \
                | sed -E 's/^\[[A-Z]*\] \[[0-9.]*\] \[([^]]*\.)?([^].]*)\]: /  \2: /; s/^  ([a-z]+)_node: /  \1: /'
        else
        sed -n "$((shown + 1)),${n}p" "$LOG_DIR/$PLANT_LABEL.log" | grep -E 't = |run complete|WARN|ERROR' \
            | sed "s/^\[[A-Z]*\] \[[0-9.]*\] \[[^]]*\]: /  ${PLANT_LABEL%_node}: /"
        fi
        shown=$n
    fi
}
STALL_REPORT=10   # s without a new line from the plant (or suite): said every STALL_REPORT s while it lasts
progress_at=$SECONDS stall_said=0
report_stall() {  # a stopped, hung or starved plant writes nothing: say so while it lasts (issue 10 trial 3, item 67)
    if [ "$shown" != "${progress_shown:-}" ]; then progress_shown=$shown progress_at=$SECONDS stall_said=0; return; fi
    local still=$((SECONDS - progress_at))
    [ "$still" -ge $((stall_said + STALL_REPORT)) ] || return 0
    stall_said=$((still - still % STALL_REPORT))
    local last; last="$(grep -oE 't = [0-9.]+ s' "$LOG_DIR/$PLANT_LABEL.log" 2>/dev/null | tail -n 1 || true)"
    echo "run_sim.sh: warning: no progress for $stall_said s (no new line in $LOG_DIR/$PLANT_LABEL.log; last: ${last:-no time yet}): is $PLANT_LABEL (pid $PLANT_PID) stopped, hung or starved?" >&"$ERR"
}
RESULT=""
while [ -z "$RESULT" ]; do
    sleep 1 &
    TICKER=$!
    wait -n -p DONE_PID "${NODE_PIDS[@]}" ${RECORDER_PID:+"$RECORDER_PID"} "$TICKER" 2>/dev/null  # no job notice: report_exit says it
    rc=$?
    if [ "${DONE_PID:-}" = "$TICKER" ]; then
        show_progress
        report_stall
        # a node that ended while bash ran a foreground command was reaped then, and `wait -n` never returns it
        DONE_PID=""; for pid in "${NODE_PIDS[@]}" ${RECORDER_PID:+"$RECORDER_PID"}; do
            group_alive "$pid" || { DONE_PID="$pid"; break; }; done
        [ -n "$DONE_PID" ] || continue
        wait "$DONE_PID" 2>/dev/null
        rc=$?
    fi
    kill "$TICKER" 2>/dev/null; wait "$TICKER" 2>/dev/null; TICKER=""
    label="$(label_of "${DONE_PID:-}")"
    show_progress
    if [ "${DONE_PID:-}" = "$PLANT_PID" ] && [ "$rc" = 0 ]; then
        RESULT=ok
    elif [ -n "$RECORDER_PID" ] && [ "${DONE_PID:-}" = "$RECORDER_PID" ]; then
        report_recorder_exit "$rc"
        RESULT=recorder
    else
        report_exit "$label" "${DONE_PID:-}" "$rc"
        RESULT=failed
        [ "$rc" = 2 ] && RESULT=refused   # the node refused a parameter at start-up: bad input
    fi
done
stop_nodes
stop_recorder
if [ "$RESULT" = recorder ]; then
    say "failed: the recorder died; the nodes were stopped; logs in $LOG_DIR"
    exit 1
fi
if [ "$RESULT" != ok ]; then
    mark_mixed_bag
    say "failed; the other nodes were stopped; logs in $LOG_DIR"
    [ "$RECORD" = 1 ] && say "bag of the run so far: $OUT/bag"
    [ "$RESULT" = refused ] && exit 2
    exit 1
fi
if [ "$RECORD" = 1 ] && [ "${RECORDER_RC:-1}" != 0 ] && [ ! -d "$OUT/bag" ]; then  # rm -rf OUT/bag mid-run: no bag to repair
    echo "run_sim.sh: the bag directory $OUT/bag was removed during the run; nothing of the recording is left" \
         "(recorder_node could not finalise it: $(status_text "${RECORDER_RC:-1}"); see $LOG_DIR/recorder_node.log)" >&"$ERR"
    exit 1
fi
if [ "$RECORD" = 1 ] && [ "${RECORDER_RC:-1}" != 0 ]; then
    echo "run_sim.sh: recorder_node exited with $(status_text "${RECORDER_RC:-1}") while finalising $OUT/bag;" \
         "the bag may be incomplete (scripts/bag.sh repair $OUT/bag recovers the complete chunks); see $LOG_DIR/recorder_node.log" >&"$ERR"
    exit 1
fi
# "run complete" only once the bag says so: a run whose data is incomplete ends with exit 1 before it
if [ "$RECORD" = 1 ]; then say "the plant finished the run; logs in $LOG_DIR"; else say "run complete; logs in $LOG_DIR"; fi
if [ "$RECORD" = 1 ]; then
    grep -E "bag finalised" "$LOG_DIR/recorder_node.log" | sed 's/^\[[A-Z]*\] \[[0-9.]*\] \[[^]]*\]: /  recorder: /'
    say "analysing the bag (scripts/analyze.sh)"
    SCENARIO=""; for kv in "${SETS[@]+"${SETS[@]}"}"; do [ "${kv%%=*}" = scenario ] && SCENARIO="${kv#*=}"; done
    # its own process group (setsid), so that a stop reaches its children too; it dies with this script
    setsid "${DIE_WITH_RUN[@]}" "$REPO/scripts/analyze.sh" "$OUT/bag" --out "$OUT" ${CONFIG:+--config "$CONFIG"} ${SCENARIO:+--scenario "$SCENARIO"} >/dev/null 2>"$LOG_DIR/analyze.log" &
    ANALYZE_PID=$! ANALYSIS=running   # in the background: a signal's trap runs at once, not after the analysis
    wait "$ANALYZE_PID"; rc=$?; ANALYZE_PID="" ANALYSIS=done
    if [ "$rc" != 0 ]; then  # the recorder finalised the bag before: only the figures are missing
        echo "run_sim.sh: the analysis (scripts/analyze.sh) ended with $(status_text "$rc"); the bag $OUT/bag is complete" \
             "(finalised before the analysis): scripts/analyze.sh $OUT/bag --out $OUT redoes the figures;" \
             "log: $LOG_DIR/analyze.log$([ -s "$LOG_DIR/analyze.log" ] && echo ":" || echo " (empty)")" >&"$ERR"
        tail -n 15 "$LOG_DIR/analyze.log" | sed 's/^/  | /' >&"$ERR"; exit 1
    fi
    grep -E "topic missing|rows have no" "$LOG_DIR/analyze.log" | sed 's/^/  /'
    culprit_log() {  # culprit_log SUMMARY: a managed node inactive in the run, else the node a gap is blamed on, else the recorder
        python -c 'import json, sys
s = json.load(open(sys.argv[1]))
inactive = [n for n, k in (("controller_node", "controller_inactive_s"), ("vehicle_bridge", "bridge_inactive_s")) if s.get(k)]
print((inactive + [g["node"] for g in s.get("gaps") or [] if g.get("node")] + ["recorder_node"])[0])' "$1" 2>/dev/null \
            || echo recorder_node
    }
    recorder_losses() {  # recorder_losses BAG: "the recorder lost N messages on TOPIC (n), ...: " (metadata.yaml), or nothing
        python - "$1/metadata.yaml" <<'PY' 2>/dev/null
import json, sys, yaml
custom = yaml.safe_load(open(sys.argv[1]))["rosbag2_bagfile_information"].get("custom_data") or {}
lost = {t: n for t, n in json.loads(custom.get("affine_nh.lost", "{}")).items() if n}
if lost:
    total = sum(lost.values())
    print(f"the recorder lost {total} message{'s' if total != 1 else ''} on " + ", ".join(f"{t} ({n})" for t, n in lost.items())
          + " (the machine was loaded? it fell behind the publishers by more than the samples they keep for a reader,"
          " the last 100 in realtime (0.1 s at 1 kHz), 5000 in lock-step: run again on a less busy machine, see"
          " uptime and other runs with pgrep -af run_sim): ")
PY
    }
    if ! python -c 'import json, sys; sys.exit(json.load(open(sys.argv[1])).get("complete", True) is False)' "$OUT/summary.json"; then
        CULPRIT="$(culprit_log "$OUT/summary.json")"   # a node named: its silence explains the gap, not the recorder's losses
        echo "run_sim.sh: the recorded data is incomplete ($(grep -o 'incomplete: .*; summary' "$LOG_DIR/analyze.log" \
              | sed 's/^incomplete: //; s/; summary$//' | head -n 1)): $([ "$CULPRIT" = recorder_node ] && recorder_losses "$OUT/bag")figures and" \
             "$OUT/summary.json (\"complete\": false) are from what was recorded; see $LOG_DIR/$CULPRIT.log and" \
             "scripts/bag.sh info $OUT/bag" >&"$ERR"
        exit 1
    fi
    say "run complete"
    say "bag:     $OUT/bag   (scripts/bag.sh info $OUT/bag)"
    say "figures: $OUT/fig2_e1.png $OUT/fig3_e1_dot.png $OUT/fig4_theta_hat_e_lambda.png $OUT/fig5_tau.png $OUT/trajectory.png"
    say "summary: $OUT/summary.json"
fi
exit 0
