"""The bridge's mavlink.* parameters (BridgeSettings) come from affine_nh_core's parameters.yaml: the
same fields and defaults, its ranges and choices refused with its messages (the bridge's own before)."""
import dataclasses
import math

import pytest

from affine_nh_core import schema
from affine_nh_sim.mavlink_bridge import BridgeSettings
from affine_nh_sim.mavlink_link import TelemetryAssembler

MAVLINK = schema.section_entries("mavlink")
PYTHON_TYPES = {"float": float, "int": int, "bool": bool, "string": str}


def test_the_mavlink_section_is_bridge_settings_fields_and_defaults():
    settings = BridgeSettings()
    assert [key.split(".", 1)[1] for key in MAVLINK] == [f.name for f in dataclasses.fields(settings)]
    for key, entry in MAVLINK.items():
        value = getattr(settings, key.split(".", 1)[1])
        assert value == entry.default and type(value) is PYTHON_TYPES[entry.type], key
        assert entry.nodes == ("vehicle_bridge",), key
    assert settings.validate() is settings
    assert TelemetryAssembler.SOURCES == schema.choices("mavlink.telemetry_source")


def _outside_inside(entry):
    r = entry.range
    if entry.type == "int":
        return [(int(r.low) - 1, int(r.low)), (int(r.high) + 1, int(r.high))]
    return [(r.low, math.nextafter(r.low, math.inf)) if r.low_open else (math.nextafter(r.low, -math.inf), r.low)]


@pytest.mark.parametrize("key", [k for k, e in MAVLINK.items() if e.range is not None])
def test_just_outside_the_range_is_refused_with_the_schemas_message(key):
    entry, name = MAVLINK[key], key.split(".", 1)[1]
    for outside, inside in _outside_inside(entry):
        with pytest.raises(ValueError) as err:
            BridgeSettings(**{name: outside}).validate()
        assert str(err.value) == f"{key}: {entry.error_text()}, got {outside!r}"
        assert getattr(BridgeSettings(**{name: inside}).validate(), name) == inside
    if entry.type == "float":
        for bad in (math.inf, math.nan):
            with pytest.raises(ValueError) as err:
                BridgeSettings(**{name: bad}).validate()
            assert str(err.value) == f"{key}: {entry.error_text(bad)}, got {bad}"
            assert "must be a finite number" in str(err.value)   # inf is > 0: no reason (trial 5)


@pytest.mark.parametrize("key", [k for k, e in MAVLINK.items() if e.choices is not None])
def test_choices_are_the_schemas(key):
    entry, name = MAVLINK[key], key.split(".", 1)[1]
    for choice in entry.choices:
        assert getattr(BridgeSettings(**{name: choice}).validate(), name) == choice
    with pytest.raises(ValueError) as err:
        BridgeSettings(**{name: "no_such_choice"}).validate()
    assert str(err.value) == f"{key}: must be one of {tuple(entry.choices)}, got 'no_such_choice'"


@pytest.mark.parametrize("name, value, message", [
    # BridgeSettings.validate's messages before they came from parameters.yaml, word for word
    ("heartbeat_timeout", 0.0, "mavlink.heartbeat_timeout: must be > 0, got 0.0"),
    ("telemetry_timeout", -1.0, "mavlink.telemetry_timeout: must be > 0, got -1.0"),
    ("command_timeout", math.inf, "mavlink.command_timeout: must be a finite number > 0, got inf"),   # (inf is > 0: trial 5 N-11)
    ("max_time_skew", 0.0, "mavlink.max_time_skew: must be > 0, got 0.0"),
    ("max_time_jump", math.nan, "mavlink.max_time_jump: must be a finite number > 0, got nan"),
    ("reconnect_period", 0, "mavlink.reconnect_period: must be > 0, got 0"),
    ("target_system", 0, "mavlink.target_system: must be in 1..255, got 0"),
    ("source_system", 256, "mavlink.source_system: must be in 1..255, got 256"),
    ("command_message", "mavlink_v3", "mavlink.command_message: must be one of ('manual_control', 'rc_override'), "
                                      "got 'mavlink_v3'"),
    ("telemetry_source", "gps", "mavlink.telemetry_source: must be one of ('auto', 'local_position', 'odometry'), "
                                "got 'gps'"),
    ("url", "udpin:127.0.0.1:99999", "mavlink.url: MAVLink URL 'udpin:127.0.0.1:99999': port 99999 out of range "
                                     "1..65535"),
    # the node's descriptor floor of 0.1 Hz, now the one bound (1/command_rate_hz is the command timer's period)
    ("command_rate_hz", 0.0, "mavlink.command_rate_hz: must be >= 0.1 (a timer period), got 0.0"),
])
def test_the_messages(name, value, message):
    with pytest.raises(ValueError) as err:
        BridgeSettings(**{name: value}).validate()
    assert str(err.value) == message
