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


def test_the_bridges_mavlink_and_vehicle_descriptors_come_from_the_schema(ros_domain):
    """vehicle_bridge declares every mavlink.* and vehicle.* key as parameters.yaml says: description,
    range (floats and ints), read-only; an out-of-range override is refused in the schema's words."""
    import rclpy
    from rclpy.parameter import Parameter
    from affine_nh_ros.parameters import StartupError, declare_node_parameter
    rclpy.init()
    try:
        node = rclpy.create_node("vehicle_bridge")
        try:
            for section in schema.NODE_SECTIONS:
                for key, entry in schema.section_entries(section).items():
                    assert declare_node_parameter(node, key) == entry.default, key
                    descriptor = node.describe_parameter(key)
                    assert descriptor.description == entry.describe("vehicle_bridge"), key
                    assert descriptor.read_only is entry.read_only, key
                    ranges = {"float": descriptor.floating_point_range, "int": descriptor.integer_range}
                    if entry.range is None or entry.type not in ranges:
                        assert not descriptor.floating_point_range and not descriptor.integer_range, key
                        continue
                    (rng,) = ranges[entry.type]
                    high = math.inf if entry.range.high is None else entry.range.high
                    assert (rng.from_value, rng.to_value) == (entry.range.low, high), key
        finally:
            node.destroy_node()
        overrides = [Parameter("mavlink.heartbeat_timeout", value=-1.0), Parameter("vehicle.half_beam", value=-0.3),
                     Parameter("mavlink.target_system", value=300), Parameter("mavlink.command_rate_hz", value=0.05)]
        node = rclpy.create_node("vehicle_bridge", parameter_overrides=overrides)
        try:
            for parameter, message in (
                    ("mavlink.heartbeat_timeout", "must be > 0, got -1.0"),
                    ("vehicle.half_beam", "must be > 0 m, got -0.3"),
                    ("mavlink.target_system", "must be in 1..255, got 300"),
                    ("mavlink.command_rate_hz", "must be >= 0.1 (a timer period), got 0.05")):
                with pytest.raises(StartupError) as err:
                    declare_node_parameter(node, parameter, 0.4 if parameter.startswith("vehicle.") else None)
                assert str(err.value) == f"parameter {parameter}: {message}"
        finally:
            node.destroy_node()
        node = rclpy.create_node("controller_node")
        try:
            with pytest.raises(StartupError, match=r"parameter mavlink.url: not listed for controller_node"):
                declare_node_parameter(node, "mavlink.url")
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown()


@pytest.mark.parametrize("key, nodes, problem", [
    ("mavlink.urll", None, "no node has a parameter 'mavlink.urll'; did you mean mavlink.url?"),
    ("vehicle.half_bem", None, "no node has a parameter 'vehicle.half_bem'; did you mean vehicle.half_beam?"),
    ("mavlink.url", None, None),
    ("vehicle.across", ("vehicle_bridge", "controller_node"), None),
    ("mavlink.url", ("plant_node", "controller_node"),
     "no node of the run (plant_node, controller_node) has a parameter 'mavlink.url'; it is a parameter of "
     "vehicle_bridge"),
])
def test_mavlink_and_vehicle_keys_are_checked_against_the_schema(key, nodes, problem):
    from affine_nh_ros.parameters import NODE_PARAMETER_SECTIONS, check_parameter_key
    assert NODE_PARAMETER_SECTIONS == schema.NODE_SECTIONS == ("mavlink", "vehicle")
    assert (check_parameter_key(key) if nodes is None else check_parameter_key(key, nodes)) == problem
