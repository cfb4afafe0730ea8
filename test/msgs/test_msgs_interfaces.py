"""affine_nh_msgs: the generated classes import, match the .msg files and issue 2, and reject bad values."""

from __future__ import annotations

import array
import math
import os
import subprocess
from pathlib import Path

import pytest

from msg_samples import (MSG_TYPES, STATUS_CONSTANTS, differences, msg_class, parse_msg_file, populated,
                         to_plain)

REPO = Path(__file__).resolve().parents[2]

# The fields that issue 2 requires (the .msg files may add more; these must stay, with these meanings).
REQUIRED_FIELDS = {
    "ConstrainedState": {"header": "std_msgs/Header", "q": "sequence<double>", "q_dot": "sequence<double>",
                         "z": "sequence<double>", "z_dot": "sequence<double>",
                         "multiplier": "sequence<double>", "constraint_residual": "sequence<double>"},
    "Reference": {"header": "std_msgs/Header", "z_d": "sequence<double>", "z_d_dot": "sequence<double>",
                  "z_d_ddot": "sequence<double>", "z_d_dddot": "sequence<double>",
                  "multiplier_d": "sequence<double>"},
    "ControlInput": {"header": "std_msgs/Header", "tau": "sequence<double>",
                     "state_stamp": "builtin_interfaces/Time"},
    "ControllerStatus": {"header": "std_msgs/Header", "e1": "sequence<double>", "e1_dot": "sequence<double>",
                         "e2": "sequence<double>", "mu": "sequence<double>", "theta_hat": "double",
                         "multiplier_error": "sequence<double>", "compute_time": "double",
                         "state_age": "double", "status": "uint8", "detail": "string"},
    "BridgeStatus": {"header": "std_msgs/Header"},
    "RecorderStatus": {"header": "std_msgs/Header"},
}


@pytest.mark.parametrize("name", MSG_TYPES)
def test_generated_class_matches_msg_file(name):
    cls = msg_class(name)
    fields, constants = parse_msg_file(name)
    assert cls.get_fields_and_field_types() == fields  # same names, types and order
    for const, (ctype, value) in constants.items():
        assert getattr(cls, const) == int(value), f"{name}.{const}"
    msg = cls()
    assert list(msg.get_fields_and_field_types()) == list(fields)


@pytest.mark.parametrize("name", MSG_TYPES)
def test_message_has_the_fields_of_issue_2(name):
    fields = msg_class(name).get_fields_and_field_types()
    for field, ftype in REQUIRED_FIELDS[name].items():
        assert fields.get(field) == ftype, f"{name}.{field}: {fields.get(field)!r}, expected {ftype!r}"


def test_controller_status_constants_are_distinct_uint8_codes():
    cls = msg_class("ControllerStatus")
    codes = {const: getattr(cls, const) for const in STATUS_CONSTANTS}
    assert codes["STATUS_OK"] == 0
    assert len(set(codes.values())) == len(codes), codes
    assert all(isinstance(c, int) and 0 <= c <= 255 for c in codes.values())
    _, constants = parse_msg_file("ControllerStatus")
    assert set(constants) == set(STATUS_CONSTANTS), "a new STATUS_* constant: add it to msg_samples.STATUS_CONSTANTS"


@pytest.mark.parametrize("name", MSG_TYPES)
def test_populated_message_sets_every_field(name):
    """The round trip compares populated messages: every field must differ from its default."""
    msg, default = to_plain(populated(name)), to_plain(msg_class(name)())
    assert not differences(msg, to_plain(populated(name)))  # deterministic, NaN compares equal
    for field in msg:
        assert differences(default[field], msg[field]), f"{name}.{field} left at its default"


def test_differences_compares_bit_for_bit():
    assert not differences({"a": [math.nan, -0.0, 1.0]}, {"a": [math.nan, -0.0, 1.0]})
    assert differences({"a": [0.0]}, {"a": [-0.0]})
    assert differences({"a": [1.0, 2.0]}, {"a": [2.0, 1.0]})
    assert differences({"a": 1.0}, {"a": 1.0 + 2**-52})
    assert differences({"a": 1, "b": 2}, {"b": 2, "a": 1})  # field order matters
    assert differences({"a": 1}, {"a": True})
    assert differences({"a": [1.0]}, {"a": [1.0, 1.0]})


def _checked(name):
    return msg_class(name)(check_fields=True)


# (type, field, wrong value): each must be refused by the setter.
WRONG_VALUES = [
    ("ConstrainedState", "q", "1.0, 2.0"),                      # a string into float64[]
    ("ConstrainedState", "q", ["1.0", "2.0"]),                   # strings inside float64[]
    ("ConstrainedState", "q", [1, 2]),                           # ints are not float64
    ("ConstrainedState", "multiplier", [1.0, None]),
    ("ConstrainedState", "header", "world"),                     # wrong type into header
    ("ConstrainedState", "system", 3),
    ("ConstrainedState", "multiplier_is_estimate", "yes"),
    ("Reference", "z_d", {"a": 1.0}.items()),
    ("Reference", "header", msg_class("ControlInput")()),        # another message into header
    ("ControlInput", "state_stamp", msg_class("Reference")().header),  # Header into a Time field
    ("ControlInput", "sequence", -1),                            # out of range for uint64
    ("ControlInput", "sequence", 2**64),
    ("ControllerStatus", "status", 256),                         # out of range for uint8
    ("ControllerStatus", "status", -1),
    ("ControllerStatus", "status", 1.0),
    ("ControllerStatus", "theta_hat", "0.5"),
    ("ControllerStatus", "theta_hat", 1),                        # an int is not float64
    ("ControllerStatus", "detail", b"bytes"),
    ("BridgeStatus", "saturation_count", -5),
    ("RecorderStatus", "received", [1.5]),
    ("RecorderStatus", "topics", "state"),
]


@pytest.mark.parametrize("name,field,value", WRONG_VALUES, ids=[f"{n}.{f}={v!r}"[:60] for n, f, v in WRONG_VALUES])
def test_wrong_type_or_range_is_rejected(name, field, value):
    msg = _checked(name)
    before = getattr(msg, field)
    with pytest.raises(AssertionError, match=field):
        setattr(msg, field, value)
    assert getattr(msg, field) == before  # the message is unchanged


def test_correct_values_are_accepted_and_stored():
    msg = _checked("ControllerStatus")
    msg.status = msg.STATUS_SINGULAR_INPUT_MATRIX
    msg.status = 255
    msg.theta_hat = -math.inf
    msg.e1 = [1.0, -2.0]
    msg.tau = array.array("d", [0.5])
    assert (msg.status, msg.theta_hat, list(msg.e1), list(msg.tau)) == (255, -math.inf, [1.0, -2.0], [0.5])
    cmd = _checked("ControlInput")
    cmd.sequence = 2**64 - 1
    assert cmd.sequence == 2**64 - 1


def test_environment_turns_field_checks_on_by_default():
    """scripts/env.sh sets ROS_PYTHON_CHECK_FIELDS=1: without it the generated setters check nothing
    (a uint8 of 300 goes out as 44, a str in a float64 field aborts the process in C)."""
    env = {k: v for k, v in os.environ.items() if k != "ROS_PYTHON_CHECK_FIELDS"}
    script = (
        "source scripts/env.sh >/dev/null && python -c '"
        "from affine_nh_msgs.msg import ControllerStatus as C\n"
        "m = C()\n"
        "try:\n    m.status = 300\nexcept AssertionError as e:\n    print(\"REJECTED\", e)\n"
        "else:\n    print(\"ACCEPTED\", m.status)'"
    )
    result = subprocess.run(["bash", "-c", script], cwd=REPO, env=env, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "REJECTED" in result.stdout and "status" in result.stdout, result.stdout + result.stderr
