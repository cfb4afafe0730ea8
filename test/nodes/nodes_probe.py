"""A ROS node inside the test process: records topics (serialized, decoded afterwards, so that it
keeps up with a 1 kHz loop) and publishes states and references like a plant and a trajectory would.

    with Probe() as probe:                      # in the test's ROS_DOMAIN_ID (set by ros_domain)
        probe.record("/affine_nh/control_input", ControlInput)
        ...
        msgs = probe.messages("/affine_nh/control_input")
"""
from __future__ import annotations

import threading
import time
from typing import Callable

import rclpy
from affine_nh_ros.executor import LeanExecutor
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

NS = "/affine_nh"
DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Probe:
    def __init__(self, name: str = "test_probe"):
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        # the nodes' executor: a lock-step run publishes four topics at 1.5 kHz or more, and with rclpy's
        # SingleThreadedExecutor this recorder fell more than the writers' history behind under load
        self.executor = LeanExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self._raw: dict[str, list[tuple[float, bytes]]] = {}
        self._types: dict[str, type] = {}
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._running = True
        self._thread.start()

    def _spin(self) -> None:
        while self._running and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutting down
                if not self._running:
                    return
                raise

    # -- recording ------------------------------------------------------------------------------
    def record(self, topic: str, msg_type, latched: bool = False) -> None:
        self._raw[topic] = []
        self._types[topic] = msg_type

        def on_message(data: bytes, topic=topic) -> None:
            with self.lock:
                self._raw[topic].append((time.monotonic(), data))

        self.node.create_subscription(msg_type, topic, on_message, LATCHED_QOS if latched else DATA_QOS, raw=True)

    def count(self, topic: str) -> int:
        with self.lock:
            return len(self._raw[topic])

    def messages(self, topic: str, since: float | None = None) -> list:
        """Decoded messages received on `topic` (those received after monotonic time `since`)."""
        with self.lock:
            raw = list(self._raw[topic])
        return [deserialize_message(data, self._types[topic]) for t, data in raw if since is None or t >= since]

    def clear(self, topic: str) -> None:
        with self.lock:
            self._raw[topic].clear()

    # -- publishing -----------------------------------------------------------------------------
    def publisher(self, msg_type, topic: str):
        return self.node.create_publisher(msg_type, topic, QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE))

    def timer(self, period: float, callback: Callable[[], None]):
        return self.node.create_timer(period, callback)

    # -- graph ----------------------------------------------------------------------------------
    def wait_for(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            time.sleep(0.05)

    def wait_for_publisher(self, topic: str, timeout: float = 30.0) -> None:
        self.wait_for(lambda: self.node.count_publishers(topic) >= 1, timeout, f"a publisher on {topic}")

    def wait_for_subscriber(self, topic: str, timeout: float = 30.0) -> None:
        self.wait_for(lambda: self.node.count_subscribers(topic) >= 1, timeout, f"a subscriber on {topic}")

    def call(self, srv_type, name: str, request, timeout: float = 10.0):
        client = self.node.create_client(srv_type, name)
        self.wait_for(lambda: client.service_is_ready(), timeout, f"service {name}")
        future = client.call_async(request)
        self.wait_for(future.done, timeout, f"the answer of {name}")
        return future.result()

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def __enter__(self) -> "Probe":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
