"""Test-side publisher process: publishes a counted stream and reports how many it published.

    publisher.py TOPIC KIND RATE_HZ COUNT [--wait-subscribers N] [--qos reliable|best_effort|latched]

KIND: state (affine_nh_msgs/ConstrainedState, boat-sized), header (std_msgs/Header),
string (std_msgs/String). Waits until N subscriptions match, publishes COUNT messages at RATE_HZ
(0: as fast as possible) with header stamps k / RATE, then prints `published TOPIC COUNT` and
stays alive (so late reliable retransmits can complete) until SIGINT.
"""

import argparse
import signal
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy


def make(kind: str, k: int, rate: float):
    stamp_ns = int(round(k * 1e9 / rate)) if rate > 0 else k * 1_000_000
    if kind == 'state':
        from affine_nh_msgs.msg import ConstrainedState
        msg = ConstrainedState()
        msg.system = 'boat_on_river'
        msg.q = [0.001 * k, 0.5, 0.25]
        msg.q_dot = [1.0, 0.1, 0.01]
        msg.z = [0.002 * k, 0.25]
        msg.z_dot = [1.0, 0.01]
        msg.multiplier = [0.1 + 1e-6 * k]
        msg.constraint_residual = [0.0]
    elif kind == 'header':
        from std_msgs.msg import Header
        msg = Header()
    else:
        from std_msgs.msg import String
        msg = String()
        msg.data = f'message {k}'
        return msg
    header = msg if kind == 'header' else msg.header
    header.stamp.sec, header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    header.frame_id = 'river'
    return msg


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument('topic')
    p.add_argument('kind', choices=['state', 'header', 'string'])
    p.add_argument('rate', type=float)
    p.add_argument('count', type=int)
    p.add_argument('--wait-subscribers', type=int, default=1)
    p.add_argument('--qos', default='reliable', choices=['reliable', 'best_effort', 'latched'])
    p.add_argument('--depth', type=int, default=10)
    a = p.parse_args()
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node('test_publisher_' + a.topic.strip('/').replace('/', '_'))
    qos = QoSProfile(depth=a.depth,
                     reliability=ReliabilityPolicy.BEST_EFFORT if a.qos == 'best_effort' else ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL if a.qos == 'latched' else DurabilityPolicy.VOLATILE)
    msg_type = type(make(a.kind, 0, a.rate))
    pub = node.create_publisher(msg_type, a.topic, qos)
    deadline = time.monotonic() + 60
    while pub.get_subscription_count() < a.wait_subscribers and time.monotonic() < deadline and not stop:
        time.sleep(0.02)
    print(f'matched {pub.get_subscription_count()} subscriber(s) on {a.topic}', flush=True)
    messages = [make(a.kind, k, a.rate) for k in range(a.count)]
    t0 = time.perf_counter()
    sent = 0
    for k, msg in enumerate(messages):
        if stop:
            break
        if a.rate > 0:
            delay = t0 + k / a.rate - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        pub.publish(msg)
        sent += 1
    elapsed = time.perf_counter() - t0
    print(f'published {a.topic} {sent} in {elapsed:.3f} s', flush=True)
    while not stop:
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
