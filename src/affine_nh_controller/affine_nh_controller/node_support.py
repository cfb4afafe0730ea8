"""ROS plumbing shared by the nodes of the suite: topic names, QoS, the executor, main(), timers.

Topic names are relative, so they live under the node namespace (default /affine_nh, change it
with `--ros-args -r __ns:=/other`); /clock is absolute. QoS follows docs/architecture.md.
"""
from __future__ import annotations

import sys
import time
from typing import Callable

import rclpy
from affine_nh_core.errors import AffineNHError
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .parameters import StartupError

DEFAULT_NAMESPACE = "/affine_nh"

STATE_TOPIC = "state"
REFERENCE_TOPIC = "reference"
CONTROL_INPUT_TOPIC = "control_input"
CONTROLLER_STATUS_TOPIC = "controller_status"
POSE_TOPIC = "pose"
ODOM_TOPIC = "odom"
DESIRED_PATH_TOPIC = "desired_path"
CLOCK_TOPIC = "/clock"

# reliable, volatile, keep last 100: the data topics (state, reference, control_input, status, pose, odom,
# /clock). The depth is a 0.1 s buffer at 1 kHz for a subscriber that falls behind (a recorder): a
# reliable writer drops a sample for a reader only once it has left the writer's history.
DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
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


def make_executor():
    """A SingleThreadedExecutor: callbacks of a node never overlap, so no locks are needed.

    rclpy.experimental.EventsExecutor (rclpy 7.1.6 wheels) was measured here to busy-poll a whole
    core even with nothing to do and to ignore SIGINT, so it is not used.
    """
    return SingleThreadedExecutor()


def run_node(node_class: Callable[[], Node], args=None) -> int:
    """main() of a node: init, build (startup errors -> message naming the parameter, exit 2), spin, clean exit.

    A node may finish on its own by completing `node.done` (an rclpy Future); its
    `exit_code` attribute is then returned. SIGINT/SIGTERM end the spin and return 0.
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
