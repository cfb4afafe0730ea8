"""Test-side processes for GraphGuard (test_graph_guard.py).

    graph_guard_probe.py guard RUN_NODES   a node running GraphGuard(RUN_NODES); prints each check's
                                           publishers on /affine_nh/state and "FOREIGN: ..." when it trips
    graph_guard_probe.py endpoint NAME     a node NAME with a publisher on /affine_nh/state
"""
import sys

import rclpy
from affine_nh_msgs.msg import ConstrainedState
from affine_nh_ros.graph_guard import GraphGuard
from rclpy.node import Node

STATE = "/affine_nh/state"


def guard(run_nodes: str) -> None:
    node = Node("trajectory_node", namespace="/affine_nh")
    guard = GraphGuard(node, run_nodes.split(","), lambda message: print(f"FOREIGN: {message}", flush=True))
    check = guard.check

    def check_and_show() -> None:
        check()
        names = sorted(info.node_name for info in node.get_publishers_info_by_topic(STATE))
        print(f"check: publishers {names}", flush=True)
    guard.check = check_and_show
    guard.timer.callback = check_and_show
    rclpy.spin(node)


def endpoint(name: str) -> None:
    node = Node(name, namespace="/affine_nh")
    node.create_publisher(ConstrainedState, STATE, 10)
    print("ready", flush=True)
    rclpy.spin(node)


if __name__ == "__main__":
    rclpy.init()
    try:
        {"guard": guard, "endpoint": endpoint}[sys.argv[1]](sys.argv[2])
    except KeyboardInterrupt:
        pass
