"""One side of the interface round trip, run as its own process by test_msgs_roundtrip.py.

    python roundtrip_peer.py sub OUT.json [TIMEOUT_S]   subscribe to every test topic; when one
        message of each key of msg_samples.populated_set() has arrived, write them (plain data)
        to OUT.json and exit 0; exit 3 naming the missing keys on timeout.
    python roundtrip_peer.py pub                        publish the populated set every 0.1 s
        until SIGINT.

Keys travel on separate topics (ControllerStatus per status code on one topic, told apart by
their status field), so nothing here compares values: the test process does.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import rclpy  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy  # noqa: E402

from msg_samples import MSG_TYPES, STATUS_CONSTANTS, msg_class, populated_set, to_plain  # noqa: E402

QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


def topic(type_name: str) -> str:
    return f"/affine_nh_test/msgs/{type_name}"


def key_of(type_name: str, msg) -> str:
    if type_name != "ControllerStatus":
        return type_name
    for const in STATUS_CONSTANTS:
        if msg.status == getattr(msg_class("ControllerStatus"), const):
            return f"ControllerStatus.{const}"
    return f"ControllerStatus.<unknown status {msg.status}>"


def subscriber(out_path: str, timeout: float) -> int:
    rclpy.init()
    node = rclpy.create_node("affine_nh_msgs_roundtrip_sub")
    expected = set(populated_set())
    received: dict[str, dict] = {}

    def callback_for(type_name):
        def callback(msg):
            received.setdefault(key_of(type_name, msg), to_plain(msg))
        return callback

    subs = [node.create_subscription(msg_class(t), topic(t), callback_for(t), QOS) for t in MSG_TYPES]
    print(f"READY {len(subs)} subscriptions, pid", flush=True)
    deadline = time.monotonic() + timeout
    while not expected <= set(received) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    missing = sorted(expected - set(received))
    Path(out_path).write_text(json.dumps(received, ensure_ascii=False, indent=1), encoding="utf-8")
    node.destroy_node()
    rclpy.shutdown()
    if missing:
        print(f"TIMEOUT after {timeout} s, missing: {missing}", flush=True)
        return 3
    print(f"DONE received {sorted(received)}", flush=True)
    return 0


def publisher() -> int:
    rclpy.init()
    node = rclpy.create_node("affine_nh_msgs_roundtrip_pub")
    messages = populated_set()
    pubs = {t: node.create_publisher(msg_class(t), topic(t), QOS) for t in MSG_TYPES}
    print(f"PUBLISHING {len(messages)} messages on {len(pubs)} topics", flush=True)
    rounds = 0
    try:
        while rclpy.ok():
            for key, msg in messages.items():
                pubs[key.split(".")[0]].publish(msg)
            rounds += 1
            rclpy.spin_once(node, timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    print(f"STOPPED after {rounds} rounds", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    if sys.argv[1] == "sub":
        sys.exit(subscriber(sys.argv[2], float(sys.argv[3]) if len(sys.argv) > 3 else 40.0))
    if sys.argv[1] == "pub":
        sys.exit(publisher())
    sys.exit(f"usage: {sys.argv[0]} sub OUT.json [TIMEOUT] | pub")
