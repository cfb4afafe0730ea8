"""The ROS descriptors, KEY_INFO and NODE_PARAMETERS come from affine_nh_core's parameters.yaml."""
import math

import pytest

from affine_nh_core import schema
from affine_nh_core.config import RunConfig


def test_key_info_and_descriptors_take_their_ranges_from_the_schema():
    from affine_nh_ros.parameters import KEY_INFO, _descriptor
    assert set(KEY_INFO) == set(schema.config_entries())
    for key, default in RunConfig().to_flat_dict().items():
        entry = schema.config_entries()[key]
        text, low, high = KEY_INFO[key]
        assert entry.describe() in text, key
        descriptor = _descriptor(key, default, entry.read_only)
        assert descriptor.read_only is entry.read_only
        if entry.type == "float" and entry.range is not None:
            (rng,) = descriptor.floating_point_range
            assert (rng.from_value, rng.to_value) == (entry.range.low, math.inf), key
        else:
            assert list(descriptor.floating_point_range) == [], key


def test_node_parameters_are_the_schemas_node_section():
    from affine_nh_ros.parameters import NODE_PARAMETERS
    assert NODE_PARAMETERS == {name: e.nodes for name, e in schema.node_entries().items()}


def test_the_controllers_run_time_keys_are_the_schemas_dynamic_ones():
    from affine_nh_controller.controller_node import GAIN_KEYS, OPTION_KEYS
    assert GAIN_KEYS + OPTION_KEYS == schema.dynamic_keys()


def test_a_node_parameter_declared_unlike_the_schema_is_refused_and_like_it_described(ros_domain):
    import rclpy
    from affine_nh_ros.parameters import StartupError, declare_node_parameter
    rclpy.init()
    try:
        node = rclpy.create_node("controller_node")
        try:
            with pytest.raises(StartupError, match=r"parameter timer_phase: high 2\.0 of controller_node "
                                                   r"disagrees with affine_nh_core/parameters.yaml \(1\.0\)"):
                declare_node_parameter(node, "timer_phase", 0.5, low=0.0, high=2.0)
            assert declare_node_parameter(node, "log_period", 1.0) == 1.0
            descriptor = node.describe_parameter("log_period")
            entry = schema.node_entries()["log_period"]
            assert descriptor.description == entry.describe("controller_node")
            assert descriptor.floating_point_range[0].from_value == entry.range.low
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown()
