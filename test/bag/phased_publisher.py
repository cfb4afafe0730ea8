"""Test-side publisher that writes while its one subscriber is gone (test_bag_recorder_dropped.py).

    phased_publisher.py TOPIC A K B

Waits for a subscriber, publishes A state messages, prints `phase1`; waits until the subscriber is dropped
(its process stopped past its DDS lease), publishes K with no subscriber, prints `phase2`; waits until it
is matched again, publishes B, prints `published TOPIC A+K+B` and stays alive until SIGINT.
"""
import sys
import time

import rclpy
from publisher import make
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy


def wait_for(condition, what: str, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            sys.exit(f"phased_publisher: no {what} in {timeout} s")
        time.sleep(0.02)


def main() -> None:
    topic, counts = sys.argv[1], [int(n) for n in sys.argv[2:5]]
    rclpy.init()
    node = Node("test_phased_publisher")
    pub = node.create_publisher(type(make("state", 0, 100.0)), topic,
                                QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    k = 0
    for phase, (count, condition, what) in enumerate(zip(counts, (
            lambda: pub.get_subscription_count() > 0, lambda: pub.get_subscription_count() == 0,
            lambda: pub.get_subscription_count() > 0), ("subscriber", "drop of the subscriber", "subscriber again"))):
        wait_for(condition, what)
        if phase == 2:
            time.sleep(1.0)     # the subscriber's side of the new match too
        for _ in range(count):
            pub.publish(make("state", k, 100.0))
            k += 1
            time.sleep(0.005)
        print(f"phase{phase + 1}" if phase < 2 else f"published {topic} {k}", flush=True)
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
