"""affine_nh_ros.topics, the one topic table: the recorder's suite topics come from it unchanged."""

from __future__ import annotations

import importlib

import pytest

topics = pytest.importorskip("affine_nh_ros.topics")


def test_the_recorder_subscribes_to_the_table_in_the_bags_channel_order():
    from affine_nh_bag_nodes import recorder_node
    assert recorder_node.SUITE_TOPICS is topics.SUITE_TOPICS
    # what recorder_node pre-subscribed before the table moved: the bag's channels, in this order
    assert [(name, tuple(entry)) for name, entry in topics.SUITE_TOPICS.items()] == [
        ('state', ('affine_nh_msgs/msg/ConstrainedState', False)),
        ('reference', ('affine_nh_msgs/msg/Reference', False)),
        ('control_input', ('affine_nh_msgs/msg/ControlInput', False)),
        ('controller_status', ('affine_nh_msgs/msg/ControllerStatus', False)),
        ('pose', ('geometry_msgs/msg/PoseStamped', False)),
        ('odom', ('nav_msgs/msg/Odometry', False)),
        ('desired_path', ('nav_msgs/msg/Path', True)),
        ('/clock', ('rosgraph_msgs/msg/Clock', False)),
    ]
    assert recorder_node.DEFAULT_REGEX == r'^(/affine_nh/.*|/clock)$'


@pytest.mark.parametrize("name", sorted(topics.TOPICS))
def test_every_topic_type_is_a_message_class(name):
    package, kind, cls = topics.TOPICS[name].type.split("/")
    assert kind == "msg"
    assert hasattr(importlib.import_module(f"{package}.msg"), cls)


def test_latched_topics_and_qos():
    assert [n for n, t in topics.TOPICS.items() if t.latched] == [topics.DESIRED_PATH_TOPIC]
    assert (topics.DATA_QOS.depth, topics.LOCKSTEP_OUTPUT_QOS.depth, topics.LATEST_QOS.depth) == (100, 5000, 1)
    assert topics.output_qos("lockstep") is topics.LOCKSTEP_OUTPUT_QOS
    assert topics.output_qos("realtime") is topics.DATA_QOS
    assert topics.input_qos("realtime") is topics.LATEST_QOS
    assert topics.input_qos("lockstep") is topics.DATA_QOS
