"""The values of node parameters given to run_sim.sh --set are checked against parameters.yaml before any
node starts, in the words the node itself uses at start-up (issue 10 trial 2, item 8: lockstep_answer_timeout
=-1|nan|inf was refused only by plant_node after the suite had started, and -1's message said the range was
[0.0, inf] while inf was then refused as not finite)."""
from __future__ import annotations

import math

import pytest
from affine_nh_core import schema
from affine_nh_ros.parameters import check_parameter_value, ros_value
from test_run_sim import run_sim_as_user

pytestmark = pytest.mark.ros


@pytest.mark.parametrize("args, said", [
    (["--set", "lockstep_answer_timeout=-1"], "parameter lockstep_answer_timeout: must be a finite number >= 0, got -1"),
    (["--set", "lockstep_answer_timeout=nan"], "parameter lockstep_answer_timeout: must be a finite number >= 0, got nan"),
    (["--set", "lockstep_answer_timeout=inf"], "parameter lockstep_answer_timeout: must be a finite number >= 0, got inf"),
    (["--set", "log_period=1e300"], "parameter log_period: must be a finite number in [0, 1e9], got 1e+300"),
    (["--set", "trigger=foo"], "parameter trigger: must be one of timer, arrival, state, got 'foo'"),
    (["--set", "realtime_priority=200"], "parameter realtime_priority: must be an integer in [0, 99], got 200"),
    (["--set", "state_timeout=abc"], "parameter state_timeout: must be a number, got 'abc'"),
    (["--set", "wait_for_recorder=maybe"], "parameter wait_for_recorder: must be true or false, got 'maybe'"),
    (["--plant", "mavlink", "--set", "mavlink.target_system=0"], "parameter mavlink.target_system: must be in 1..255, got 0"),
    (["--plant", "mavlink", "--set", "vehicle.half_beam=-1"], "parameter vehicle.half_beam: must be > 0 m, got -1"),
])
def test_a_bad_node_parameter_value_is_refused_before_any_node(tmp_path, args, said):
    res = run_sim_as_user(tmp_path, *args)
    assert res.returncode == 2, res.stdout + res.stderr
    assert f"run_sim.sh: --set {args[-1]}: {said}" in res.stderr, res.stderr
    assert "started" not in res.stdout and "Traceback" not in res.stderr, res.stdout + res.stderr
    assert not (tmp_path / "run").exists()


def _bad_value(entry: schema.Entry) -> str | None:
    """A text that parameters.yaml refuses for `entry`, or None (a free string, a code check)."""
    if entry.check == "code" or entry.type == "float_list":
        return None
    if entry.type == "bool":
        return "maybe"
    if entry.type in ("float", "int"):
        return "abc"
    if isinstance(entry.choices, list):
        return "no_such_choice"
    return None


def test_every_checkable_node_parameter_of_the_schema_is_checked_up_front():
    entries = dict(schema.node_entries())
    for section in schema.NODE_SECTIONS:
        entries.update(schema.section_entries(section))
    checked = 0
    for name, entry in entries.items():
        bad = _bad_value(entry)
        if bad is not None:
            assert check_parameter_value(name, bad), name
            checked += 1
        if entry.type == "float":
            assert check_parameter_value(name, "nan") and check_parameter_value(name, "inf"), name
        if entry.range is not None and entry.range.low is not None and entry.type in ("float", "int"):
            below = entry.range.low - 1 if entry.type == "int" else entry.range.low - 1.0
            assert check_parameter_value(name, str(below)), name
        if entry.type in ("float", "int", "bool") and not isinstance(entry.default, dict):
            assert check_parameter_value(name, str(entry.default).lower()) is None, (name, entry.default)
    assert checked >= 30, checked


@pytest.mark.parametrize("text, value", [("1", 1), ("-1", -1), ("0x10", 16), ("010", 8), ("1.5", 1.5),
                                         ("1e300", 1e300), ("true", True), ("off", False), ("abc", "abc"),
                                         ("1e999", "1e999"), (".inf", math.inf), ("inf", math.inf)])
def test_values_are_typed_as_rcl_types_a_p_override(text, value):
    assert ros_value(text) == value and type(ros_value(text)) is type(value)


def test_the_node_refuses_the_same_value_in_the_same_words(ros_process):
    """plant_node started by hand (not through run_sim.sh) says what run_sim.sh's check says."""
    plant = ros_process("affine_nh_sim", "plant_node", "--ros-args", "-p", "lockstep_answer_timeout:=inf")
    assert plant.wait(60) == 2, plant.describe()
    assert "parameter lockstep_answer_timeout: must be a finite number >= 0, got inf" in plant.output(), plant.describe()
    plant = ros_process("affine_nh_sim", "plant_node", "--ros-args", "-p", "lockstep_answer_timeout:=nan")
    assert plant.wait(60) == 2, plant.describe()
    assert "parameter lockstep_answer_timeout: must be a finite number >= 0, got nan" in plant.output(), plant.describe()
