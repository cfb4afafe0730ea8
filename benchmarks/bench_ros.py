"""Benchmark of the ROS node suite (not a test): run by scripts/bench_ros.sh, prints figures with baselines.

1. real time at 1 kHz for --duration s (plant_node, trajectory_node, controller_node in mode
   realtime): the share of control periods longer than 1.5 ms and their p50/p99/max (from the
   controller_status stamps), against an rclpy timer doing nothing at the same rate measured here
   first; the state-to-command latency (a ControlInput's arrival at a subscriber minus the stamp
   of the state it was computed from) p50/p99/max, against a bare publish -> echo -> receive
   round trip between two processes measured here first. With --scheduling auto (the default)
   the nodes run under SCHED_FIFO and pinned to CPUs when permitted (scheduling_args); the
   output says which.
2. lock-step at 1 kHz for --lockstep-duration s: simulated seconds per wall second, against the
   offline closed loop of affine_nh_core on the same configuration and the one-round-trip-per-period
   bound of the ping-pong baseline.
Both runs are made twice, as three processes and as one (affine_nh_bringup `suite`: the same nodes
on one executor, run_sim.sh --processes one), and the two are compared (one/three).
The floor of the suite's own loop is measured too: the same ping-pong with both processes on the
nodes' LeanExecutor doing no work, back to back (what a lock-step loop with no computation would
reach) and one per period at 1 kHz (what a realtime loop with no computation would see).
Every process is started the way `ros2 run` resolves it, in the ROS_DOMAIN_ID of the environment.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions

from affine_nh_core.config import load_config
from affine_nh_core.errors import ConfigError
from affine_nh_core.resources import check_run_size

NS = "/affine_nh"


def executable(package: str, name: str) -> str:
    from ament_index_python.packages import get_package_prefix
    return str(Path(get_package_prefix(package)) / "lib" / package / name)


class Proc:
    """A node subprocess in its own process group, output to a log file."""

    def __init__(self, argv: list[str], log_dir: Path, label: str):
        self.label = label
        self.log = log_dir / f"{label}.log"
        env = dict(os.environ, PYTHONUNBUFFERED="1", RCUTILS_LOGGING_BUFFERED_STREAM="0")
        self.popen = subprocess.Popen(argv, stdout=open(self.log, "wb"), stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, env=env, start_new_session=True)

    def stop(self) -> None:
        for sig, timeout in ((signal.SIGINT, 10), (signal.SIGTERM, 5), (signal.SIGKILL, 5)):
            if self.popen.poll() is not None:
                return
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                return
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                pass

    def text(self) -> str:
        return self.log.read_text(errors="replace")


def require_alive(procs: list[Proc], what: str) -> None:
    """A node of the run that ended early stops the benchmark, naming it: no figures from a partial run."""
    for proc in procs:
        rc = proc.popen.poll()
        if rc is not None:
            raise SystemExit(f"bench_ros: {what}: {proc.label} exited with status {rc} before the run ended "
                             f"(log {proc.log}):\n{proc.text()[-2000:]}")


def require_samples(label: str, values: np.ndarray, log_dir: Path) -> None:
    """A baseline that measured nothing stops the benchmark with a message (not a numpy error)."""
    if len(values) == 0:
        raise SystemExit(f"bench_ros: baseline '{label}': no round trip came back within 60 s "
                         f"(the echo process's log is in {log_dir})")


def stats_ms(x: np.ndarray) -> str:
    return (f"p50 {np.percentile(x, 50) * 1e3:.3f} ms, p99 {np.percentile(x, 99) * 1e3:.3f} ms, "
            f"max {x.max() * 1e3:.3f} ms")


# ---- baselines --------------------------------------------------------------------------------
def baseline_timer(node: Node, executor, rate: float, duration: float) -> np.ndarray:
    """Periods of an rclpy timer doing nothing at `rate` (same executor type as the nodes)."""
    stamps: list[int] = []
    timer = node.create_timer(1.0 / rate, lambda: stamps.append(node.get_clock().now().nanoseconds))
    end = time.monotonic() + duration
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
    node.destroy_timer(timer)
    return np.diff(np.array(stamps)) * 1e-9


ECHO = textwrap.dedent("""
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from affine_nh_msgs.msg import ControlInput
    rclpy.init()
    node = Node("bench_echo")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(ControlInput, "bench_pong", qos)
    node.create_subscription(ControlInput, "bench_ping", pub.publish, qos)
    try:
        rclpy.spin(node)
    except BaseException:
        pass
""")


def baseline_round_trip(node: Node, executor, log_dir: Path, count: int) -> np.ndarray:
    """publish -> echo process -> receive, `count` times, with the suite's message type and QoS."""
    from affine_nh_msgs.msg import ControlInput
    script = log_dir / "bench_echo.py"
    script.write_text(ECHO)
    echo = Proc([sys.executable, str(script)], log_dir, "bench_echo")
    try:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        pub = node.create_publisher(ControlInput, "bench_ping", qos)
        times: list[float] = []
        sent = [0.0]
        msg = ControlInput()
        msg.tau = [1.0, 2.0]

        def on_pong(_msg) -> None:
            times.append(time.perf_counter() - sent[0])
            if len(times) < count:
                sent[0] = time.perf_counter()
                pub.publish(msg)

        sub = node.create_subscription(ControlInput, "bench_pong", on_pong, qos)
        deadline = time.monotonic() + 30
        while (pub.get_subscription_count() < 1 or node.count_publishers("bench_pong") < 1) \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        time.sleep(0.5)
        sent[0] = time.perf_counter()
        pub.publish(msg)
        deadline = time.monotonic() + 60
        while len(times) < count and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.5)
        node.destroy_subscription(sub)
        node.destroy_publisher(pub)
        return np.array(times)
    finally:
        echo.stop()


LEAN_ECHO = textwrap.dedent("""
    import rclpy
    from rclpy.node import Node
    from affine_nh_ros.executor import LeanExecutor
    from affine_nh_ros.topics import DATA_QOS
    from affine_nh_msgs.msg import ControlInput
    rclpy.init()
    node = Node("bench_lean_echo")
    pub = node.create_publisher(ControlInput, "bench_lean_pong", DATA_QOS)
    node.create_subscription(ControlInput, "bench_lean_ping", pub.publish, DATA_QOS)
    executor = LeanExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except BaseException:
        pass
""")


def lean_round_trips(log_dir: Path, count: int, paced_rate: float) -> tuple[np.ndarray, np.ndarray]:
    """The floor of the suite's own loop: ping -> echo -> pong between two processes that both run the
    nodes' LeanExecutor and do no work, with the nodes' QoS.

    Returns (back to back, paced): `count` round trips sent one after the other (a lock-step loop with
    no computation), then `count` sent one per period of a timer at `paced_rate` (a realtime loop with
    no computation: the CPUs idle between periods, as they do in the realtime run).
    """
    from affine_nh_ros.executor import LeanExecutor
    from affine_nh_ros.topics import DATA_QOS
    from affine_nh_msgs.msg import ControlInput
    script = log_dir / "bench_lean_echo.py"
    script.write_text(LEAN_ECHO)
    echo = Proc([sys.executable, str(script)], log_dir, "bench_lean_echo")
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("bench_lean_ping", namespace="/", context=context)
    executor = LeanExecutor(context=context)
    executor.add_node(node)
    try:
        pub = node.create_publisher(ControlInput, "bench_lean_ping", DATA_QOS)
        sent: dict[int, int] = {}
        times: list[int] = []
        msg = ControlInput()
        msg.tau = [1.0, 2.0]
        back_to_back = [True]

        def ping() -> None:
            msg.sequence += 1
            sent[msg.sequence] = time.perf_counter_ns()
            pub.publish(msg)

        def on_pong(pong) -> None:
            start = sent.pop(pong.sequence, None)
            if start is not None:
                times.append(time.perf_counter_ns() - start)
                if back_to_back[0] and len(times) < count:
                    ping()

        node.create_subscription(ControlInput, "bench_lean_pong", on_pong, DATA_QOS)
        deadline = time.monotonic() + 30
        while (pub.get_subscription_count() < 1 or node.count_publishers("bench_lean_pong") < 1) \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        time.sleep(0.5)
        ping()
        deadline = time.monotonic() + 60
        while len(times) < count and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.5)
        result_back_to_back = np.array(times) * 1e-9
        back_to_back[0] = False
        times.clear()
        sent.clear()
        timer = node.create_timer(1.0 / paced_rate, lambda: ping() if msg.sequence < 2 * count + 10 else None)
        deadline = time.monotonic() + 60
        while len(times) < count and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.5)
        node.destroy_timer(timer)
        return result_back_to_back, np.array(times) * 1e-9
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
        echo.stop()


# ---- the suite --------------------------------------------------------------------------------
def scheduling_args(node_name: str, enabled: bool) -> list[str]:
    """Real-time scheduling of a node in the realtime run (see affine_nh_ros.scheduling.apply_scheduling).

    SCHED_FIFO for the controller and the plant (80) and the trajectory node (70); with two or more
    CPUs the controller gets the last one to itself and the plant and trajectory share the others.
    """
    if not enabled:
        return []
    priority = {"controller_node": 80, "plant_node": 80, "trajectory_node": 70}[node_name]
    args = ["-p", f"realtime_priority:={priority}"]
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) >= 2:
        mine = cpus[-1:] if node_name == "controller_node" else cpus[:-1]
        args += ["-p", "cpu_affinity:=" + ",".join(str(c) for c in mine)]
    return args


def scheduling_permitted() -> str:
    """'' if this process may use SCHED_FIFO (tried in a child process), else the reason."""
    probe = subprocess.run([sys.executable, "-c", "import os; os.sched_setscheduler(0, os.SCHED_FIFO, "
                            "os.sched_param(1))"], capture_output=True, text=True)
    return "" if probe.returncode == 0 else (probe.stderr.strip().splitlines() or ["failed"])[-1]


def start_composed(mode: str, duration: float, log_dir: Path, realtime_scheduling: bool = False,
                   controller_extra: list[str] = ()) -> Proc:
    """The three nodes in one process (affine_nh_bringup suite); real-time: priority 80, nothing pinned."""
    return Proc([executable("affine_nh_bringup", "suite"), "--ros-args", "-p", f"mode:={mode}",
                 "-p", f"run.duration:={duration}", *controller_extra,
                 *(["-p", "realtime_priority:=80"] if realtime_scheduling else [])], log_dir, f"{mode}_one_process")


def start_suite(mode: str, duration: float, log_dir: Path, extra: list[str], realtime_scheduling: bool = False,
                controller_extra: list[str] = ()):
    args = ["--ros-args", "-p", f"mode:={mode}", "-p", f"run.duration:={duration}", *extra]
    procs = [Proc([executable("affine_nh_controller", "controller_node"), *args, *controller_extra,
                   *scheduling_args("controller_node", realtime_scheduling)], log_dir, f"{mode}_controller"),
             Proc([executable("affine_nh_controller", "trajectory_node"), *args,
                   *scheduling_args("trajectory_node", realtime_scheduling)], log_dir, f"{mode}_trajectory")]
    # controller_node is a managed node: configure, then activate it, as scripts/run_sim.sh does (lock-step:
    # before the plant starts; realtime: beside it, see run_sim.sh); wait_active() waits for it
    procs.append(start_lifecycle(mode, log_dir))
    return procs


def start_lifecycle(mode: str, log_dir: Path) -> Proc:
    """configure, then activate, the managed controller_node (of three processes or of the composed one)."""
    return Proc([sys.executable, "-m", "affine_nh_ros.lifecycle", "--timeout", "60", f"{NS}/controller_node",
                 "configure", "activate"], log_dir, f"{mode}_lifecycle")


def release_plant(node: Node, executor, plant: Proc) -> None:
    """The plant waits (wait_for_recorder) until this node stands in for a recorder, which it does once
    the controller is active: the measured run starts with the controller commanding (a short run
    started beside the transitions could end before the activation)."""
    from affine_nh_msgs.msg import ConstrainedState
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    subs = [node.create_subscription(kind, f"{NS}/{topic}", lambda _msg: None, qos, raw=True)
            for kind, topic in ((ConstrainedState, "state"), (PoseStamped, "pose"), (Odometry, "odom"))]
    deadline = time.monotonic() + 60
    while "controller found: running" not in plant.text() and plant.popen.poll() is None \
            and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    for sub in subs:
        node.destroy_subscription(sub)


def wait_active(procs: list[Proc]) -> None:
    """The lifecycle process of start_suite (the last of procs) ended with 0, else stop the benchmark."""
    lifecycle = procs[-1]     # in procs while it runs: a signal meanwhile stops it with the others
    try:
        rc = lifecycle.popen.wait(timeout=90)
    except subprocess.TimeoutExpired:
        rc = None
    procs.pop()
    if rc != 0:
        lifecycle.stop()
        for p in reversed(procs):
            p.stop()
        raise SystemExit(f"bench_ros: the controller could not be activated (log {lifecycle.log}):\n{lifecycle.text()}")


def realtime_run(node: Node, executor, duration: float, log_dir: Path, realtime_scheduling: bool = False,
                 trigger: str | None = None, processes: str = "three"):
    from affine_nh_msgs.msg import ControllerStatus
    statuses: list[bytes] = []
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    subs = [node.create_subscription(ControllerStatus, f"{NS}/controller_status", statuses.append, qos, raw=True)]
    trigger_args = ["-p", f"trigger:={trigger}"] if trigger else []
    procs = [] if processes == "one" else start_suite("realtime", duration, log_dir, [], realtime_scheduling,
                                                      trigger_args)
    try:
        deadline = time.monotonic() + 60
        while processes == "three" and node.count_publishers(f"{NS}/controller_status") < 1 \
                and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        if processes == "one":   # plant, controller and trajectory: the plant's figures are in this log
            plant = start_composed("realtime", duration, log_dir, realtime_scheduling,
                                   [*trigger_args, "-p", "wait_for_recorder:=true"])
        else:
            plant = Proc([executable("affine_nh_sim", "plant_node"), "--ros-args", "-p", "mode:=realtime",
                          "-p", f"run.duration:={duration}", "-p", "wait_for_recorder:=true",
                          *scheduling_args("plant_node", realtime_scheduling)], log_dir, "realtime_plant")
        # every process in procs from its start (the finally stops them, a signal included); the plant
        # last once wait_active has taken the lifecycle client off the end
        if processes == "three":
            procs.insert(len(procs) - 1, plant)
        else:
            procs += [plant, start_lifecycle("realtime", log_dir)]
        wait_active(procs)
        release_plant(node, executor, plant)
        while plant.popen.poll() is None:
            require_alive(procs[:-1], "real-time run")
            executor.spin_once(timeout_sec=0.1)
        require_alive(procs[:-1], "real-time run")
        if plant.popen.returncode != 0:
            raise SystemExit(f"bench_ros: real-time run: plant_node exited with status {plant.popen.returncode} "
                             f"(log {plant.log}):\n{plant.text()[-2000:]}")
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        for p in reversed(procs):
            p.stop()
        for s in subs:
            node.destroy_subscription(s)
    status_msgs = [deserialize_message(d, ControllerStatus) for d in statuses]
    # the run: from the first to the last OK period (before: waiting; after the plant's end: stale)
    ok_index = [i for i, m in enumerate(status_msgs) if m.status == ControllerStatus.STATUS_OK]
    if not ok_index:
        raise SystemExit("real-time run: the controller never computed a command")
    run = status_msgs[ok_index[0]:ok_index[-1] + 1]
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in run])
    periods = np.diff(stamps) * 1e-9
    ok = [m for m in run if m.status == ControllerStatus.STATUS_OK]
    state_age = np.array([m.state_age for m in ok])
    compute = np.array([m.compute_time for m in ok])
    # measured where tau is used: plant_node logs receipt minus state stamp over the run
    match = re.search(r"state-to-command latency .*?(\d+) commands\): p50 ([0-9.]+) ms, p99 ([0-9.]+) ms, "
                      r"max ([0-9.]+) ms", plant.text())
    latency = None if not match else tuple(float(match.group(i)) * 1e-3 for i in (2, 3, 4)) + (int(match.group(1)),)
    scheduling = [f"{p.label.split('_', 1)[1]}: {m.group(1)}" for p in procs
                  for m in [re.search(r"(scheduling: .*|realtime_priority=.* not applied .*)", p.text())] if m]
    return periods, latency, len(ok), state_age, compute, scheduling


def lockstep_run(duration: float, log_dir: Path, processes: str = "three") -> tuple[float, float]:
    procs = [] if processes == "one" else start_suite("lockstep", duration, log_dir, [])
    try:   # every process in procs from its start (the finally stops them, a signal included); the plant last
        if processes == "three":
            wait_active(procs)
            procs.append(Proc([executable("affine_nh_sim", "plant_node"), "--ros-args", "-p", "mode:=lockstep",
                               "-p", f"run.duration:={duration}"], log_dir, "lockstep_plant"))
        else:
            procs += [start_composed("lockstep", duration, log_dir), start_lifecycle("lockstep", log_dir)]
            wait_active(procs)
        plant = procs[-1]
        deadline = time.monotonic() + max(600.0, 60 * duration)
        while plant.popen.poll() is None and time.monotonic() < deadline:
            require_alive(procs[:-1], "lock-step run")
            time.sleep(0.1)
        rc = plant.popen.poll()
    finally:
        for p in reversed(procs):
            p.stop()
    match = re.search(r"run complete: ([0-9.]+) s simulated in ([0-9.]+) s wall", plant.text())
    if rc != 0 or not match:
        raise SystemExit(f"lock-step run failed (exit {rc}):\n{plant.text()[-3000:]}")
    return float(match.group(1)), float(match.group(2))


def offline_speed(duration: float) -> float:
    from affine_nh_core.closed_loop import run_closed_loop
    config = load_config(overrides={"run.duration": duration})
    start = time.perf_counter()
    run_closed_loop(config)
    return duration / (time.perf_counter() - start)


def report_realtime(node: Node, executor, args, log_dir: Path, refused: str, base_periods: np.ndarray,
                    rtt: np.ndarray, paced_rtt: np.ndarray, processes: str) -> tuple[float, float]:
    """The real-time run as three processes or one, printed; (share of periods > 1.5 ms, latency p99 in s)."""
    tag = "[realtime]" if processes == "three" else "[realtime, one process]"
    periods, latency, ok, state_age, compute, scheduling = realtime_run(node, executor, args.duration, log_dir,
                                                                        not refused, args.trigger, processes)
    print(f"{tag} scheduling: {'; '.join(scheduling) if scheduling else 'normal'}"
          + (f" (real-time scheduling not used: {refused})" if refused else ""), flush=True)
    late = float(np.mean(periods > 1.5e-3)) if len(periods) else float("nan")
    base_late = float(np.mean(base_periods > 1.5e-3))
    print(f"{tag} 1 kHz for {args.duration:g} s (trigger {args.trigger or 'timer'}): {len(periods)} control "
          f"periods ({ok} OK), "
          f"{100 * late:.3f}% longer than 1.5 ms (target < 0.1%; baseline timer {100 * base_late:.3f}%); "
          f"period {stats_ms(periods)}", flush=True)
    if latency is None:
        print(f"{tag} state-to-command latency: not reported by plant_node (see its log)", flush=True)
    else:
        p50, p99, worst, n = latency
        print(f"{tag} state-to-command latency at the plant ({n} commands): p50 {p50 * 1e3:.3f} ms, "
              f"p99 {p99 * 1e3:.3f} ms, max {worst * 1e3:.3f} ms (target p99 < 1 ms); "
              f"p50 = {p50 / np.percentile(rtt, 50):.2f}x, p99 = {p99 / np.percentile(rtt, 99):.2f}x the bare "
              f"round trip's; the LeanExecutor round trip at 1 kHz with no work alone has p99 "
              f"{np.percentile(paced_rtt, 99) * 1e3:.3f} ms", flush=True)
    print(f"{tag} at the controller: state age {stats_ms(state_age)}; compute time "
          f"p50 {np.percentile(compute, 50) * 1e6:.0f} us, p99 {np.percentile(compute, 99) * 1e6:.0f} us",
          flush=True)
    return late, (float("nan") if latency is None else latency[1])


def report_lockstep(args, log_dir: Path, rtt: np.ndarray, lean_rtt: np.ndarray, processes: str) -> float:
    """The lock-step run as three processes or one, printed; its simulated s per wall s."""
    tag = "[lockstep]" if processes == "three" else "[lockstep, one process]"
    simulated, wall = lockstep_run(args.lockstep_duration, log_dir, processes)
    offline = offline_speed(args.lockstep_duration)
    speed = simulated / wall
    bound = 1e-3 / float(np.percentile(rtt, 50))
    floor = 1e-3 / float(np.mean(lean_rtt))
    print(f"{tag} 1 kHz, {simulated:g} s simulated in {wall:.2f} s wall: {speed:.2f} simulated s per "
          f"wall s (target >= 2); offline closed loop {offline:.1f} simulated s per wall s "
          f"(ROS/offline = {speed / offline:.3f}); one bare round trip per period would give {bound:.2f} "
          f"(ROS/bound = {speed / bound:.2f}); one LeanExecutor round trip per period with no work (mean) "
          f"{floor:.2f} (ROS/floor = {speed / floor:.2f})", flush=True)
    return speed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Benchmark of the ROS node suite (real time and lock-step).")
    ap.add_argument("--duration", type=float, default=60.0, help="s of the real-time run (default 60)")
    ap.add_argument("--lockstep-duration", type=float, default=20.0, help="s of the lock-step run (default 20)")
    ap.add_argument("--round-trips", type=int, default=5000, help="round trips of the latency baseline")
    ap.add_argument("--out", default=None, help="directory for the node logs (default: a temporary one)")
    ap.add_argument("--scheduling", choices=("auto", "off"), default="auto",
                    help="realtime run: SCHED_FIFO and CPU pinning of the nodes when permitted (auto, the "
                         "default) or normal scheduling (off)")
    ap.add_argument("--trigger", choices=("arrival", "timer", "state"), default=None,
                    help="realtime run: the controller's trigger parameter (default: the node's, timer)")
    args = ap.parse_args(argv)
    for name, value in (("--duration", args.duration), ("--lockstep-duration", args.lockstep_duration)):
        if not (math.isfinite(value) and value > 0):
            ap.error(f"{name} must be a positive number of seconds, got {value!r}")
        try:   # one sample a period is kept (and the lock-step's offline baseline holds a Timeseries)
            check_run_size(load_config(overrides={"run.duration": value}), holds="offline")
        except ConfigError as exc:
            ap.error(f"{name} {value:g}: {exc}")
    if args.round_trips < 1:
        ap.error(f"--round-trips must be at least 1, got {args.round_trips}")
    log_dir = Path(args.out or tempfile.mkdtemp(prefix="affine_nh_bench_ros_"))
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        ap.error(f"--out {args.out}: cannot create the directory ({exc.strerror})")
    rate = 1000.0
    temporary = args.out is None      # removed after a run that measured everything; kept (and named) otherwise
    print(f"bench_ros: ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}, logs in {log_dir}"
          f"{' (removed at the end unless the benchmark fails; --out keeps them)' if temporary else ''}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}", flush=True)

    # our own handlers: rclpy's would shut the context down under the running benchmark (RCLError tracebacks)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGTERM, _interrupted)
    node = Node("bench_ros", namespace="/")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        rc = _benchmark(args, node, executor, log_dir, rate)
        if temporary and rc == 0:
            shutil.rmtree(log_dir, ignore_errors=True)
        elif temporary:
            print(f"bench_ros: the logs are kept in {log_dir}", file=sys.stderr)
        return rc
    except KeyboardInterrupt as exc:   # Ctrl-C or SIGTERM: the finally blocks have stopped every process started
        name = "SIGTERM" if isinstance(exc, Terminated) else "SIGINT"
        print(f"bench_ros: interrupted ({name}); nothing measured is reported, logs in {log_dir}", file=sys.stderr)
        return 143 if name == "SIGTERM" else 130
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the benchmark is, like Ctrl-C's KeyboardInterrupt."""


def _interrupted(signum, _frame) -> None:
    raise Terminated()


def _benchmark(args, node, executor, log_dir: Path, rate: float) -> int:
    """The baselines, the real-time run and the lock-step run, printed as they come."""
    base_periods = baseline_timer(node, executor, rate, min(args.duration, 10.0))
    rtt = baseline_round_trip(node, executor, log_dir, args.round_trips)
    require_samples("publish -> echo process -> receive", rtt, log_dir)
    print(f"[baseline] empty rclpy timer at 1 kHz ({len(base_periods)} periods): "
          f"{100 * np.mean(base_periods > 1.5e-3):.3f}% > 1.5 ms; {stats_ms(base_periods)}", flush=True)
    print(f"[baseline] publish -> echo process -> receive ({len(rtt)} round trips, ControlInput, "
          f"reliable): {stats_ms(rtt)}", flush=True)
    lean_rtt, paced_rtt = lean_round_trips(log_dir, args.round_trips, rate)
    require_samples("LeanExecutor back to back", lean_rtt, log_dir)
    require_samples("LeanExecutor at 1 kHz", paced_rtt, log_dir)
    print(f"[baseline] the same on the nodes' LeanExecutor, no work ({len(lean_rtt)} back to back): "
          f"{stats_ms(lean_rtt)}; one per period at 1 kHz ({len(paced_rtt)}): {stats_ms(paced_rtt)}",
          flush=True)

    refused = scheduling_permitted() if args.scheduling == "auto" else "--scheduling off"
    realtime = {processes: report_realtime(node, executor, args, log_dir, refused, base_periods, rtt, paced_rtt,
                                           processes) for processes in ("three", "one")}
    lockstep = {processes: report_lockstep(args, log_dir, rtt, lean_rtt, processes)
                for processes in ("three", "one")}
    (late3, p99_3), (late1, p99_1) = realtime["three"], realtime["one"]
    print(f"[one vs three] lock-step: {lockstep['one']:.2f} against {lockstep['three']:.2f} simulated s per "
          f"wall s (one/three = {lockstep['one'] / lockstep['three']:.2f}); realtime: periods > 1.5 ms "
          f"{100 * late1:.3f}% against {100 * late3:.3f}%, latency p99 {p99_1 * 1e3:.3f} against "
          f"{p99_3 * 1e3:.3f} ms (load average {os.getloadavg()[0]:.2f})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
