"""Helpers of the MAVLink tests: free loopback UDP ports, the emulator process and its record,
an in-process rclpy probe that records the bridge's and controller's topics."""

from __future__ import annotations

import json
import random
import socket
import sys
import threading
import time
from pathlib import Path

from helpers import RosProcess

REPO = Path(__file__).resolve().parents[2]
EMULATOR_SCRIPT = REPO / "scripts" / "vehicle_emulator.sh"
PORT_RANGE = range(14600, 14700)


def free_udp_port() -> int:
    """A UDP port of 127.0.0.1 in 14600-14699 that nothing is bound to right now."""
    ports = list(PORT_RANGE)
    random.SystemRandom().shuffle(ports)
    for port in ports:
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            continue
        finally:
            probe.close()
        return port
    raise RuntimeError("no free UDP port in 14600-14699 on 127.0.0.1")


def start_emulator(ros_process, port: int, record: Path, *args: str) -> RosProcess:
    """scripts/vehicle_emulator.sh sending to the bridge at udpin:127.0.0.1:port; stopped at teardown."""
    proc = RosProcess(["bash", str(EMULATOR_SCRIPT), "--url", f"udpout:127.0.0.1:{port}", "--record", str(record),
                       *args], domain_id=None, log_path=record.with_suffix(".log"), name="vehicle_emulator")
    ros_process.processes.append(proc)
    return proc


def read_record(path: Path) -> list[dict]:
    """The emulator's JSON lines (a line cut by a kill is skipped)."""
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return rows


def bridge_args(port: int, *extra: str) -> list[str]:
    return ["--ros-args", "-p", f"mavlink.url:=udpin:127.0.0.1:{port}", *extra]


# The controller computes once per new state (trigger:=state): the vehicle's telemetry sets the pace.
REALTIME_50HZ = ["-p", "mode:=realtime", "-p", "run.control_rate_hz:=50.0", "-p", "state_timeout:=0.2",
                 "-p", "reference_timeout:=0.2", "-p", "trigger:=state"]


class Probe:
    """An rclpy node in this process recording topics of /affine_nh, spun in a thread."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("mavlink_test_probe", namespace="/affine_nh", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.messages: dict[str, list] = {}
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while self.running and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # shutting down
                return

    def record(self, topic: str, msg_type) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.messages[topic] = []
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)

        def callback(msg, topic=topic):
            with self.lock:
                self.messages[topic].append((time.time(), msg))
        self.node.create_subscription(msg_type, topic, callback, qos)

    def publisher(self, topic: str, msg_type):
        return self.node.create_publisher(msg_type, topic, 10)

    def get(self, topic: str) -> list:
        with self.lock:
            return list(self.messages[topic])

    def wait_for(self, condition, timeout: float, what: str, poll: float = 0.05):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = condition()
            if value:
                return value
            time.sleep(poll)
        counts = {topic: len(messages) for topic, messages in self.messages.items()}
        statuses = {}
        for _, msg in self.messages.get("controller_status", []):
            statuses[msg.status] = statuses.get(msg.status, 0) + 1
        raise AssertionError(f"timed out after {timeout} s waiting for {what} (messages so far {counts}, "
                             f"controller statuses {statuses})")

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=2.0)
        try:
            self.node.destroy_node()
            self.rclpy.shutdown(context=self.context)
        except Exception:
            pass


def stamp_s(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def log(text: str) -> None:
    print(text, file=sys.stderr, flush=True)
