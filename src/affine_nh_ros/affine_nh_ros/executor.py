"""The executor of a suite node and its main(): LeanExecutor, run_node, the safe stop of managed nodes,
flushing publishers at the end."""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
import traceback
from typing import Callable, Sequence

import rclpy
from affine_nh_core.errors import AffineNHError
from rclpy._rclpy_pybind11 import RCLError
from rclpy.duration import Duration
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from .parameters import StartupError


class LeanExecutor(Executor):
    """A single-threaded executor for a fixed set of nodes and entities, doing per wait only what it must.

    rclpy's SingleThreadedExecutor rebuilds its entity lists, a context stack and a new wait set and
    runs each callback as a Task through a generator on every wait: measured here as about half of a
    node's CPU per lock-step period. This one keeps the nodes' subscriptions, timers and services
    in lists (rebuilt only when a node wakes the executor, i.e. an entity was created or
    destroyed), reuses one wait set, and calls the callbacks directly. Callbacks never overlap, as
    with the SingleThreadedExecutor; several nodes (a composed process) share the one wait set. An
    exception from a callback leaves with `failed_node` set to the node whose callback raised.
    Clients complete the future of call_async. Not handled:
    coroutine callbacks, tasks and waitables (the QoS event handlers of publishers and
    subscriptions: an incompatible-QoS notice is not logged); the nodes of this suite use none.
    """

    def __init__(self, *, context=None):
        super().__init__(context=context)
        self._stale = True
        self.failed_node: Node | None = None

    def wake(self) -> None:
        self._stale = True            # an entity was added or removed: rebuild before the next wait
        super().wake()

    def _rebuild(self) -> None:
        self._stale = False
        nodes = list(self._nodes)
        self._subs = [e for n in nodes for e in n.subscriptions]
        self._timers = [e for n in nodes for e in n.timers]
        self._services = [e for n in nodes for e in n.services]
        self._clients = [e for n in nodes for e in n.clients]
        self._owner = {id(e): n for n in nodes for e in (*n.subscriptions, *n.timers, *n.services, *n.clients)}
        self._guards = [self._guard, self._sigint_gc]
        self._wait_set = _rclpy.WaitSet(len(self._subs), len(self._guards), len(self._timers),
                                        len(self._clients), len(self._services), 0, self._context.handle)

    def spin_once(self, timeout_sec: float | None = None) -> None:
        if not self._nodes:
            raise RuntimeError("LeanExecutor has no node")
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
        current = None               # the entity whose callback runs (to name its node if it raises)
        try:
            for i, tmr in enumerate(self._timers):
                if ws.is_ready("timer", i) and tmr.handle.is_timer_ready():
                    tmr.handle.call_timer()
                    current = tmr
                    tmr.callback()
                    if self._stale:
                        return            # the callback created or destroyed an entity: the rest waits
            for i, sub in enumerate(self._subs):
                if ws.is_ready("subscription", i):
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is not None:
                        current = sub
                        sub.callback(taken[0])
                    if self._stale:
                        return
            for i, srv in enumerate(self._services):
                if ws.is_ready("service", i):
                    request, header = srv.handle.service_take_request(srv.srv_type.Request)
                    if header is not None:
                        current = srv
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
        except BaseException:
            self.failed_node = self._owner.get(id(current))
            raise

    def spin_once_until_future_complete(self, future, timeout_sec=None) -> None:
        self.spin_once(timeout_sec if isinstance(timeout_sec, (int, float)) else None)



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


#: the signals that stop a node process; each is a clean stop (run_node returns 0, as on SIGINT)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
#: s the safe stop of the active managed nodes may take (their deactivate, then their readers'
#: acknowledgements); a vehicle link that is gone must not hang the exit. Below run_sim.sh's 5 s from
#: SIGINT to SIGTERM.
SAFE_STOP_TIMEOUT = 3.0


class StopSignals:
    """SIGINT, SIGTERM and SIGHUP complete `stopped` with the ROS context still up, so that the active
    managed nodes can still publish while they deactivate (rclpy's own handlers shut the context down).

    Python runs a handler only in the main thread between bytecodes, and that thread sleeps in the
    executor's wait: the signal's byte on a wakeup fd lets a thread complete `stopped`, which wakes
    the executor. While the nodes are built a signal raises KeyboardInterrupt (as before); once the
    safe stop runs, a further signal is ignored (the stop is bounded by SAFE_STOP_TIMEOUT).
    """

    def __init__(self) -> None:
        self.stopped = Future()
        self.phase = "starting"               # starting -> spinning -> stopping
        self._read_fd, self._write_fd = os.pipe()
        os.set_blocking(self._write_fd, False)
        self._previous = {sig: signal.signal(sig, self._on_signal) for sig in STOP_SIGNALS}
        self._previous_fd = signal.set_wakeup_fd(self._write_fd, warn_on_full_buffer=False)
        self._thread = threading.Thread(target=self._wait_for_signal, name="stop_signals", daemon=True)
        self._thread.start()

    def _on_signal(self, signum, frame) -> None:
        if self.phase == "starting":
            raise KeyboardInterrupt

    def _wait_for_signal(self) -> None:
        while True:
            byte = os.read(self._read_fd, 1)
            if byte in (b"", b"\0"):          # closed, or close() asks the thread to end
                return
            if byte[0] in STOP_SIGNALS and not self.stopped.done():   # (another handler's signal: not ours)
                self.stopped.set_result(signal.Signals(byte[0]).name)

    def spin_ended(self) -> str:
        """From here (the safe stop) a signal no longer interrupts; the signal that ended the spin, or ''."""
        self.phase = "stopping"
        return self.stopped.result() if self.stopped.done() else ""

    def close(self) -> None:
        """The previous handlers again (a signal during the nodes' destruction acts as it did before)."""
        signal.set_wakeup_fd(self._previous_fd)
        for sig, handler in self._previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        try:
            os.write(self._write_fd, b"\0")
        except BlockingIOError:               # a full pipe: the thread has bytes to read and ends at the close
            pass
        self._thread.join(timeout=1.0)
        os.close(self._read_fd)
        os.close(self._write_fd)


def _is_active(node: Node) -> bool:
    # rclpy's LifecycleNode has no public accessor of its state
    return isinstance(node, LifecycleNode) and node._state_machine.current_state[1] == "active"


def _deactivate(node: LifecycleNode, why: str) -> None:
    node.get_logger().info(f"{why}: deactivating (the safe stop before the process exits)")
    try:
        result = node.trigger_deactivate()
    except Exception as exc:  # noqa: BLE001 - the process exits anyway; say why the node may not be safe
        result = f"{type(exc).__name__}: {exc}"
    if result != TransitionCallbackReturn.SUCCESS:
        node.get_logger().error(f"{why}: the deactivate transition failed ({result})")


def stop_managed_nodes(nodes: Sequence[Node], why: str, timeout: float = SAFE_STOP_TIMEOUT) -> list[Node]:
    """Deactivate every active managed node (the bridge: neutral thrust, disarm; the controller: tau = 0
    in realtime), each in its own thread, and wait for the readers of what they published, within
    `timeout` s: then the process exits anyway, saying so. Returns the nodes deactivated (or tried)."""
    active = [node for node in nodes if _is_active(node)]
    deadline = time.monotonic() + timeout
    workers = [threading.Thread(target=_deactivate, args=(node, why), name="safe_stop", daemon=True)
               for node in active]
    for worker in workers:
        worker.start()
    for node, worker in zip(active, workers):
        worker.join(max(0.0, deadline - time.monotonic()))
        if worker.is_alive():
            node.get_logger().error(f"{why}: the deactivate transition did not end within {timeout:g} s; "
                                    "exiting anyway (a vehicle's own failsafe must act)")
    for node, worker in zip(active, workers):
        if not worker.is_alive():
            flush_publishers(node, max(0.0, deadline - time.monotonic()))
    return active


#: the log line of a managed node that reached finalized (run_sim.sh looks for it to name the cause)
FINALIZED_TEXT = "shut down through its lifecycle (finalized)"


#: s between the shutdown transition and the end of the process: the ChangeState response must still reach
#: the client (seen: a controller under SCHED_FIFO that exited at once lost it, and lifecycle.sh then failed)
FINALIZED_GRACE = 1.0


def end_when_finalized(node: Node) -> None:
    """A managed node's on_shutdown: finalized, it can never act again, so its process ends (FINALIZED_GRACE s
    later) with status 1 (run_nodes: the node's `done`), instead of living on silent until a signal."""
    node.get_logger().error(f"{FINALIZED_TEXT}: it can never act again; ending the process with status 1")
    node.exit_code = 1

    def end() -> None:
        timer.cancel()
        if not node.done.done():
            node.done.set_result(True)
    timer = node.create_timer(FINALIZED_GRACE, end)


def run_node(node_class: Callable[[], Node], args=None) -> int:
    """main() of a node: init, build (startup errors -> message naming the parameter, exit 2), spin, clean exit.

    A node may finish on its own by completing `node.done` (an rclpy Future); it then waits for
    its readers to acknowledge what it published (flush_publishers) and its `exit_code` attribute
    is returned. SIGINT/SIGTERM/SIGHUP end the spin and return 0. Either way an active managed node
    is deactivated first (stop_managed_nodes).
    """
    return run_nodes([node_class], args)


def _name_of(factory: Callable[[], Node]) -> str:
    factory = getattr(factory, "func", factory)          # a functools.partial(NodeClass, ...)
    return getattr(factory, "NODE_NAME", getattr(factory, "__name__", "node"))


def run_nodes(factories: Sequence[Callable[[], Node]], args=None) -> int:
    """run_node for several nodes in one process on one executor (composition, as ros2/examples' composed).

    The nodes are built in order; the first whose `done` completes ends the run with its
    `exit_code` (the plant: 0 at run.duration; the trajectory node's graph guard: 1), after every
    node's publishers are flushed. With more than one node, an ending other than 0 and a callback
    that raises are reported on stderr naming the node (`trajectory_node: ended the run with status 1`,
    `plant_node: failed: ...`, exit 1); a node that cannot start says so as run_node does (exit 2).
    However the spin ends (a node's `done`, a signal, a callback that raised), every active managed
    node is deactivated before the nodes are destroyed (stop_managed_nodes, bounded in time).
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)   # StopSignals handles them
    stop = StopSignals()
    nodes: list[Node] = []
    exit_code = 0
    composed = len(factories) > 1
    factory = factories[0]
    executor = None
    try:
        for factory in factories:
            nodes.append(factory())
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        stop.phase = "spinning"
        finished = _spin_until_one_is_done(executor, nodes, stop.stopped)
        signalled = stop.spin_ended()
        if rclpy.ok():
            stop_managed_nodes(nodes, f"the run ended ({finished.get_name()})" if finished else signalled or "stopping")
        if finished is not None and rclpy.ok():   # finished on its own, not stopped by a signal
            for node in nodes:
                flush_publishers(node)
        exit_code = int(getattr(finished, "exit_code", 0))
        if composed and exit_code != 0:
            print(f"{finished.get_name()}: ended the run with status {exit_code}", file=sys.stderr, flush=True)
    except (StartupError, AffineNHError) as exc:
        print(f"{_name_of(factory)}: cannot start: {exc}", file=sys.stderr, flush=True)
        exit_code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        exit_code = _exit_code_of(nodes)
    except RCLError:
        if rclpy.ok():
            raise
        # the context was shut down while the executor was building its wait set
        exit_code = _exit_code_of(nodes)
    except Exception as exc:   # noqa: BLE001 - a callback raised: one process, so name the node
        if not composed:
            raise
        failed = getattr(executor, "failed_node", None)
        traceback.print_exc()
        print(f"{failed.get_name() if failed is not None else 'a node of the process'}: failed: "
              f"{type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        exit_code = 1
    finally:
        stop.spin_ended()
        if rclpy.ok():
            stop_managed_nodes(nodes, "stopping")   # after an exception; nothing left to do when the stop above ran
        stop.close()
        for node in reversed(nodes):
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 - shutting down anyway
                pass
        if rclpy.ok():
            rclpy.shutdown()
    return exit_code


def _spin_until_one_is_done(executor, nodes: Sequence[Node], stopped: Future) -> Node | None:
    """Spin until a node's `done` future (or `stopped`: a signal) completes; the node that is done, else None."""
    waiting = [(node, node.done) for node in nodes if getattr(node, "done", None) is not None]
    ended = Future()

    def end(_future) -> None:
        if not ended.done():
            ended.set_result(None)
    for _node, done in waiting:
        done.add_done_callback(end)
    stopped.add_done_callback(end)
    executor.spin_until_future_complete(ended)
    return next((node for node, done in waiting if done.done()), None)


def _exit_code_of(nodes: Sequence[Node]) -> int:
    """After a signal: a node that already set a non-zero exit code keeps it, else 0."""
    return next((int(getattr(n, "exit_code", 0)) for n in nodes if getattr(n, "exit_code", 0)), 0)
