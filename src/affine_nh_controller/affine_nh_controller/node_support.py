"""ROS plumbing shared by the nodes of the suite: topic names, QoS, the executor, main(), timers.

Topic names are relative, so they live under the node namespace (default /affine_nh, change it
with `--ros-args -r __ns:=/other`); /clock is absolute. QoS follows docs/architecture.md.
"""
from __future__ import annotations

import os
import sys
import time
from collections import Counter
from typing import Callable

import rclpy
from affine_nh_core.errors import AffineNHError
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .parameters import StartupError, declare_node_parameter, require_registered

DEFAULT_NAMESPACE = "/affine_nh"

STATE_TOPIC = "state"
REFERENCE_TOPIC = "reference"
CONTROL_INPUT_TOPIC = "control_input"
CONTROLLER_STATUS_TOPIC = "controller_status"
POSE_TOPIC = "pose"
ODOM_TOPIC = "odom"
DESIRED_PATH_TOPIC = "desired_path"
CLOCK_TOPIC = "/clock"

#: the topics of a run (docs/interfaces.md), what GraphGuard watches for endpoints of other nodes
SUITE_TOPICS = (STATE_TOPIC, REFERENCE_TOPIC, CONTROL_INPUT_TOPIC, CONTROLLER_STATUS_TOPIC, POSE_TOPIC,
                ODOM_TOPIC, DESIRED_PATH_TOPIC, CLOCK_TOPIC)

# reliable, volatile, keep last 100: the data topics (state, reference, control_input, status, pose, odom,
# /clock). The depth is a 0.1 s buffer at 1 kHz for a subscriber that falls behind (a recorder): a
# reliable writer drops a sample for a reader only once it has left the writer's history.
DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# reliable, volatile, keep last 1000: the publishers of a lock-step run. The loop runs faster than real
# time, as fast as plant and controller allow, and a reader in Python that records several topics
# (a recorder, a test probe) can fall more than 0.1 s of samples behind it under load; 1000 samples
# (about 200 kB per topic) keep such a reader lossless for 1 s of lag. Depth is not matched.
LOCKSTEP_OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# reliable, volatile, keep last 1: what a realtime node reads (the newest sample wins; a node that
# fell behind never works through a backlog of old states). Compatible with DATA_QOS publishers.
LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# reliable, transient local, keep last 1: the desired path (late joiners such as a viewer get it)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

MODES = ("lockstep", "realtime")


def input_qos(mode: str) -> QoSProfile:
    """Subscriptions to state / reference / control_input: every sample in lockstep, the newest in realtime."""
    return LATEST_QOS if mode == "realtime" else DATA_QOS


class LeanExecutor(Executor):
    """A single-threaded executor for one node with a fixed set of entities, doing per wait only what it must.

    rclpy's SingleThreadedExecutor rebuilds its entity lists, a context stack and a new wait set and
    runs each callback as a Task through a generator on every wait: measured here as about half of a
    node's CPU per lock-step period. This one keeps the node's subscriptions, timers and services
    in lists (rebuilt only when the node wakes the executor, i.e. an entity was created or
    destroyed), reuses one wait set, and calls the callbacks directly. Callbacks never overlap, as
    with the SingleThreadedExecutor. Clients complete the future of call_async. Not handled:
    coroutine callbacks, tasks and waitables (the QoS event handlers of publishers and
    subscriptions: an incompatible-QoS notice is not logged); the nodes of this suite use none.
    """

    def __init__(self, *, context=None):
        super().__init__(context=context)
        self._stale = True

    def wake(self) -> None:
        self._stale = True            # an entity was added or removed: rebuild before the next wait
        super().wake()

    def _rebuild(self) -> None:
        self._stale = False
        node = next(iter(self._nodes))
        self._subs = list(node.subscriptions)
        self._timers = list(node.timers)
        self._services = list(node.services)
        self._clients = list(node.clients)
        self._guards = [self._guard, self._sigint_gc]
        self._wait_set = _rclpy.WaitSet(len(self._subs), len(self._guards), len(self._timers),
                                        len(self._clients), len(self._services), 0, self._context.handle)

    def spin_once(self, timeout_sec: float | None = None) -> None:
        if len(self._nodes) != 1:
            raise RuntimeError("LeanExecutor runs exactly one node")
        if self._stale:
            self._rebuild()
        ws = self._wait_set
        ws.clear_entities()
        for sub in self._subs:
            ws.add_subscription(sub.handle)
        for tmr in self._timers:
            ws.add_timer(tmr.handle)
        for srv in self._services:
            ws.add_service(srv.handle)
        for cli in self._clients:
            ws.add_client(cli.handle)
        for gc in self._guards:
            ws.add_guard_condition(gc.handle)
        ws.wait(-1 if timeout_sec is None else int(timeout_sec * 1e9))
        if not self._context.ok():
            raise ExternalShutdownException()
        for i, tmr in enumerate(self._timers):
            if ws.is_ready("timer", i) and tmr.handle.is_timer_ready():
                tmr.handle.call_timer()
                tmr.callback()
                if self._stale:
                    return            # the callback created or destroyed an entity: the rest waits
        for i, sub in enumerate(self._subs):
            if ws.is_ready("subscription", i):
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is not None:
                    sub.callback(taken[0])
                if self._stale:
                    return
        for i, srv in enumerate(self._services):
            if ws.is_ready("service", i):
                request, header = srv.handle.service_take_request(srv.srv_type.Request)
                if header is not None:
                    srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
                if self._stale:
                    return
        for i, cli in enumerate(self._clients):
            if ws.is_ready("client", i):
                header, response = cli.handle.take_response(cli.srv_type.Response)
                if header is not None:
                    try:
                        future = cli.get_pending_request(header.request_id.sequence_number)
                    except KeyError:      # the request was cancelled
                        continue
                    future._set_executor(self)
                    future.set_result(response)

    def spin_once_until_future_complete(self, future, timeout_sec=None) -> None:
        self.spin_once(timeout_sec if isinstance(timeout_sec, (int, float)) else None)


def output_qos(mode: str) -> QoSProfile:
    """Publishers of the data topics: keep last 100 in realtime, 1000 in lockstep (see LOCKSTEP_OUTPUT_QOS)."""
    return LOCKSTEP_OUTPUT_QOS if mode == "lockstep" else DATA_QOS


def make_executor():
    """The LeanExecutor (see there); AFFINE_NH_EXECUTOR=single selects rclpy's SingleThreadedExecutor.

    rclpy.experimental.EventsExecutor (rclpy 7.1.6 wheels) was measured here to busy-poll (about a
    third of a core per node in a lock-step run) and not to return from spin() on SIGINT, so it is
    not used.
    """
    if os.environ.get("AFFINE_NH_EXECUTOR", "lean") == "single":
        return SingleThreadedExecutor()
    return LeanExecutor()


#: s a node that finishes on its own waits for its readers' acknowledgements. Fast DDS repairs a sample
#: a reader missed (a full shared-memory queue) only at the writer's next periodic heartbeat, up to 3 s
#: later, and a reliable reader delivers nothing after the gap until then: a writer that exits before
#: took every later sample of that topic with it (seen: a recorder got 9 of 150 poses of a run).
FLUSH_TIMEOUT = 5.0


def flush_publishers(node: Node, timeout: float = FLUSH_TIMEOUT) -> bool:
    """Wait until every reliable reader has acknowledged all the node published; warn naming the topics that did not."""
    deadline = time.monotonic() + timeout
    unacknowledged = []
    for publisher in list(node.publishers):
        remaining = max(0.0, deadline - time.monotonic())
        if not publisher.wait_for_all_acked(Duration(seconds=remaining)):
            unacknowledged.append(publisher.topic_name)
    if unacknowledged:
        node.get_logger().warning(f"exiting with samples not acknowledged after {timeout:g} s on "
                                  f"{', '.join(unacknowledged)}: a reader there may miss the end of the run")
    return not unacknowledged


def run_node(node_class: Callable[[], Node], args=None) -> int:
    """main() of a node: init, build (startup errors -> message naming the parameter, exit 2), spin, clean exit.

    A node may finish on its own by completing `node.done` (an rclpy Future); it then waits for
    its readers to acknowledge what it published (flush_publishers) and its `exit_code` attribute
    is returned. SIGINT/SIGTERM end the spin and return 0.
    """
    rclpy.init(args=args)
    node = None
    exit_code = 0
    try:
        node = node_class()
        executor = make_executor()
        executor.add_node(node)
        done = getattr(node, "done", None)
        if done is not None:
            executor.spin_until_future_complete(done)
            if rclpy.ok():               # finished on its own, not stopped by a signal
                flush_publishers(node)
        else:
            executor.spin()
        exit_code = int(getattr(node, "exit_code", 0))
    except (StartupError, AffineNHError) as exc:
        name = getattr(node_class, "NODE_NAME", getattr(node_class, "__name__", "node"))
        message = f"{name}: cannot start: {exc}"
        print(message, file=sys.stderr, flush=True)
        exit_code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        exit_code = int(getattr(node, "exit_code", 0)) if node is not None else 0
    except RCLError:
        if rclpy.ok():
            raise
        # SIGINT/SIGTERM shut the context down while the executor was building its wait set
        exit_code = int(getattr(node, "exit_code", 0)) if node is not None else 0
    finally:
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 - shutting down anyway
                pass
        if rclpy.ok():
            rclpy.shutdown()
    return exit_code


def apply_scheduling(node: Node) -> None:
    """Optional real-time scheduling of the node's process: parameters realtime_priority and cpu_affinity.

    realtime_priority > 0 puts every thread of the process (the executor's and the DDS threads)
    under SCHED_FIFO at that priority, so the control loop preempts ordinary processes on a busy
    machine (the kernel still leaves them 5% of each CPU, sched_rt_runtime_us). cpu_affinity
    ("1", "0,1") pins the threads to those CPUs. Both need the permission (root or CAP_SYS_NICE);
    without it the node says so once and runs with normal scheduling. 0 and "" (the defaults)
    change nothing.
    """
    priority = declare_node_parameter(node, "realtime_priority", 0, "SCHED_FIFO priority of the process's "
                                      "threads (1-99; 0 = normal scheduling)", low=0, high=99)
    # dynamically typed: -p cpu_affinity:=1 arrives as an integer, -p cpu_affinity:=0,1 as a string
    require_registered(node, "cpu_affinity")
    affinity = str(node.declare_parameter("cpu_affinity", "", ParameterDescriptor(
        description="CPUs to pin the process's threads to, comma-separated ('' = unchanged)", read_only=True,
        dynamic_typing=True)).value)
    try:
        cpus = {int(c) for c in affinity.split(",") if c.strip()}
    except ValueError as exc:
        raise StartupError(f"parameter cpu_affinity: expected CPU numbers like '0,1', got {affinity!r}") from exc
    if not priority and not cpus:
        return
    done = []
    try:
        for tid in (int(t) for t in os.listdir("/proc/self/task")):
            if cpus:
                os.sched_setaffinity(tid, cpus)
            if priority:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        node.get_logger().warning(f"realtime_priority={priority} cpu_affinity={affinity!r} not applied "
                                  f"({exc}): running with normal scheduling")
        return
    if priority:
        done.append(f"SCHED_FIFO priority {priority}")
    if cpus:
        done.append(f"CPUs {sorted(cpus)}")
    node.get_logger().info(f"scheduling: {', '.join(done)}")


def sleep_until_phase(period_ns: int, phase_ns: int, clock_ns: Callable[[], int] = time.time_ns,
                      margin_ns: int = 200_000) -> int:
    """Sleep until the next wall-clock instant t with t = phase (mod period); return t in ns.

    A timer created right after this fires at t + period, t + 2 period, ... so timers of
    different processes created this way keep a fixed phase to each other (the plant's samples
    at phase 0, the controller at a fraction of the period after them).
    """
    now = clock_ns()
    target = now - (now % period_ns) + phase_ns % period_ns
    while target < now + margin_ns:
        target += period_ns
    delay = target - clock_ns()
    if delay > 0:
        time.sleep(delay / 1e9)
    return target


class GraphGuard:
    """One run per ROS graph: stop the run when a suite topic has an endpoint that is not the run's own.

    The rule (docs/interfaces.md, "One run per domain"): each node of the run (`run_nodes`, by node
    name) has at most one publisher and one subscription on each of SUITE_TOPICS. An endpoint of any
    other node (a stray node, `ros2 topic pub`/`echo`) or a second one under a run node's name (a second
    run's node) is foreign: the data would mix, so `on_foreign(message)` is called once. Checked every
    PERIOD s of wall time; the endpoint lists are read only when a count changed (at start-up).
    """
    PERIOD = 0.5
    #: checks an endpoint may stay without a node name (discovery in progress) before it counts as foreign
    UNNAMED_CHECKS = 10
    _UNKNOWN = "_NODE_NAME_UNKNOWN_"

    def __init__(self, node: Node, run_nodes: list[str], on_foreign: Callable[[str], None]):
        self.node = node
        self.run_nodes = list(run_nodes)
        self.on_foreign = on_foreign
        self.topics = [node.resolve_topic_name(t) for t in SUITE_TOPICS]
        self.counts: dict[tuple[str, str], int] = {}
        self.unnamed_checks = 0
        self.tripped = False
        self.timer = node.create_timer(self.PERIOD, self.check)

    def check(self) -> None:
        if self.tripped:
            return
        node = self.node
        unnamed = False
        for topic in self.topics:
            for kind, count, infos in (("publisher", node.count_publishers, node.get_publishers_info_by_topic),
                                       ("subscription", node.count_subscribers,
                                        node.get_subscriptions_info_by_topic)):
                n = count(topic)
                if self.counts.get((topic, kind)) == n:
                    continue
                foreign, waiting = self.foreign(infos(topic))
                if not waiting:
                    self.counts[(topic, kind)] = n      # read again next time while a name is unknown
                unnamed = unnamed or waiting
                if foreign:
                    self.trip(kind, topic, foreign)
                    return
        self.unnamed_checks = self.unnamed_checks + 1 if unnamed else 0

    def trip(self, kind: str, topic: str, foreign: list[str]) -> None:
        self.tripped = True
        self.on_foreign(
            f"foreign {kind} on {topic}: {'; '.join(foreign)} (this run's nodes: {', '.join(self.run_nodes)}; "
            f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}). Another run or a stray node on this domain "
            "would mix its messages into the run's: stop it, or run on a free domain (unset ROS_DOMAIN_ID)")

    def foreign(self, endpoints) -> tuple[list[str], bool]:
        """(the endpoints beyond one per run node, described by node; whether a node name is not known yet)."""
        seen = Counter()
        found = []
        waiting = False
        for info in endpoints:
            name = info.node_name
            if not name or name == self._UNKNOWN:   # discovered before its participant's node list
                waiting = True
                if self.unnamed_checks >= self.UNNAMED_CHECKS:
                    found.append(f"an endpoint without a ROS node name (still unnamed after "
                                 f"{self.UNNAMED_CHECKS * self.PERIOD:g} s)")
                continue
            fqn = info.node_namespace.rstrip("/") + "/" + name
            seen[name] += 1
            if name not in self.run_nodes:
                found.append(f"node {fqn} is not part of this run")
            elif seen[name] == 2:
                found.append(f"a second node named {fqn} (another run's, one started by hand, or one killed less "
                             "than about 20 s ago: DDS keeps a dead process's endpoints until its lease ends; "
                             f"find a live one with: pgrep -af {name})")
        return found, waiting
