"""parameters.yaml is the one home of every key: it covers RunConfig exactly, its defaults are the
configuration's, its ranges are what validation enforces (with its messages), docs hold its table."""
import dataclasses
import difflib
import math
from pathlib import Path

import pytest
import yaml

from affine_nh_core import schema
from affine_nh_core.config import RunConfig, load_config
from affine_nh_core.controller import DEFAULT_SINGULARITY_CONDITION_MAX, ControllerGains
from affine_nh_core.errors import ConfigError
from affine_nh_core.vessel import VesselConfig, load_vessel_config

REPO = Path(__file__).resolve().parents[2]
PYTHON_TYPES = {"float": float, "int": int, "bool": bool, "string": str, "float_list": list}
CONFIG = schema.config_entries()
SCALAR_BOUNDED = [k for k, e in CONFIG.items() if e.range is not None and e.check is None and e.type == "float"]
CODE_CHECKED = [k for k, e in CONFIG.items() if e.range is not None and e.check == "code"]
# just inside the range, these keys meet another key's check (a period that no step divides, no sample)
CROSS_CHECKED = {"run.duration", "run.control_rate_hz", "run.integrator_dt"}


def test_schema_covers_exactly_the_runconfig_keys():
    flat = RunConfig().to_flat_dict()
    assert set(CONFIG) ^ set(flat) == set()
    assert list(CONFIG) == list(flat)            # same order: the doc table follows the dataclasses


def test_every_entry_has_every_field():
    raw = yaml.safe_load(schema.SCHEMA_PATH.read_text())
    assert set(raw) == {"config", "node", *schema.NODE_SECTIONS}
    for section in ("config", "node") + schema.NODE_SECTIONS:
        for name, body in raw[section].items():
            assert set(schema.FIELDS) <= set(body), (name, set(schema.FIELDS) - set(body))
            assert set(body) <= set(schema.FIELDS + schema.OPTIONAL_FIELDS), name
            assert body["type"] in schema.TYPES and isinstance(body["read_only"], bool), name
            assert body["description"], name
            assert (section != "config") == bool(body.get("nodes")), name
            if section in schema.NODE_SECTIONS:
                assert name.startswith(section + ".") and "vehicle_bridge" in body["nodes"], name
                assert body["range"] is None or body["reason"], f"{name}: a bound needs its reason"


@pytest.mark.parametrize("old, new, error", [
    ("    unit: kg\n", "", r"plant.m: missing \['unit'\]"),
    ("  vehicle.half_beam:\n", "  half_beam:\n", r"vehicle: half_beam: expected vehicle.NAME"),  # not its section's
])
def test_a_broken_entry_is_refused(tmp_path, old, new, error):
    text = schema.SCHEMA_PATH.read_text().replace(old, new, 1)
    path = tmp_path / "parameters.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=error):
        schema.load(str(path))


def test_schema_defaults_are_load_configs():
    """Built-in defaults, config/paper.yaml and the schema agree key by key (types too)."""
    built_in = load_config().to_flat_dict()
    paper = load_config(REPO / "config" / "paper.yaml").to_flat_dict()
    for key, entry in CONFIG.items():
        assert entry.default == built_in[key] == paper[key], key
        assert type(entry.default) is PYTHON_TYPES[entry.type] is type(built_in[key]), key


def test_controller_gains_defaults_are_the_schemas():
    gains = ControllerGains()
    for f in dataclasses.fields(gains):
        assert getattr(gains, f.name) == CONFIG[f"controller.{f.name}"].default, f.name
    assert DEFAULT_SINGULARITY_CONDITION_MAX == CONFIG["controller.singularity_condition_max"].default


def _outside_inside(entry):
    r = entry.range
    if r.low_open:
        return r.low, math.nextafter(r.low, math.inf)
    return math.nextafter(r.low, -math.inf), r.low


@pytest.mark.parametrize("key", SCALAR_BOUNDED)
def test_just_outside_the_range_is_refused_with_the_schemas_message(key):
    entry = CONFIG[key]
    outside, inside = _outside_inside(entry)
    with pytest.raises(ConfigError) as err:
        load_config(overrides={key: outside})
    assert str(err.value) == f"{key}: {entry.error_text()}, got {outside!r}"
    if key in CROSS_CHECKED:
        with pytest.raises(ConfigError) as err:
            load_config(overrides={key: inside})
        assert entry.error_text() not in str(err.value)
    else:
        assert load_config(overrides={key: inside}).to_flat_dict()[key] == inside


def test_the_theorem_1_message_is_generated_from_the_schema():
    with pytest.raises(ConfigError) as err:
        load_config(overrides={"controller.alpha1": 0.3})
    assert str(err.value) == "controller.alpha1: must be > 0.5 (proof of Theorem 1), got 0.3"


@pytest.mark.parametrize("key", CODE_CHECKED)
def test_code_checked_ranges_refuse_just_outside(key):
    entry = CONFIG[key]
    outside, inside = _outside_inside(entry)
    value = [outside] if entry.type == "float_list" else outside
    with pytest.raises(ConfigError, match=rf"^{key}: must be"):
        load_config(overrides={key: value})
    load_config(overrides={key: [inside] if entry.type == "float_list" else inside})


@pytest.mark.parametrize("key", [k for k, e in CONFIG.items() if isinstance(e.choices, list)])
def test_choices_are_the_schemas(key):
    entry = CONFIG[key]
    for choice in entry.choices:
        schema.config_entries()[key].check_value(choice)
    with pytest.raises(ConfigError, match=rf"^{key}: must be one of \({', '.join(map(repr, entry.choices))}\)"):
        load_config(overrides={key: "no_such_choice"})


def test_dynamic_keys_are_the_gains_and_the_robust_options():
    assert schema.dynamic_keys() == (
        "controller.alpha1", "controller.alpha2", "controller.ks", "controller.k_lambda", "controller.gamma",
        "controller.theta_hat0", "controller.boundary_layer", "controller.adaptation_dead_zone",
        "controller.theta_hat_max", "controller.leakage")


def test_the_doc_table_is_the_generated_one():
    doc = (REPO / "docs" / "interfaces.md").read_text()
    begin, end = doc.index(schema.TABLE_BEGIN), doc.index(schema.TABLE_END) + len(schema.TABLE_END)
    in_doc, generated = doc[begin:end] + "\n", schema.markdown()
    diff = "".join(difflib.unified_diff(in_doc.splitlines(True), generated.splitlines(True), "docs/interfaces.md",
                                        "generated"))
    assert in_doc == generated, ("the parameter table of docs/interfaces.md is not parameters.yaml's; regenerate "
                                 "it: cd src/affine_nh_core && python -m affine_nh_core.schema --write "
                                 "../../docs/interfaces.md\n" + diff)


def test_the_generator_is_a_command(capsys):
    assert schema.main(["--markdown"]) == 0
    assert capsys.readouterr().out == schema.markdown()
    assert schema.main([]) == 2


# ---- vehicle.*: VesselConfig (the vessel calibration of the bridge and the emulator) -------------
VEHICLE = schema.section_entries("vehicle")


def test_the_vehicle_section_is_vessel_configs_fields_and_defaults():
    fields = [f.name for f in dataclasses.fields(VesselConfig)]
    assert [key.split(".", 1)[1] for key in VEHICLE] == fields == list(VesselConfig.FIELDS)
    repo = load_vessel_config(str(REPO / "config" / "vehicle.yaml")).to_flat_dict()
    built_in = VesselConfig().to_flat_dict()
    for key, entry in VEHICLE.items():
        assert entry.default == built_in[key] == repo[key], key
        assert type(entry.default) is PYTHON_TYPES[entry.type] is type(built_in[key]), key
    assert set(yaml.safe_load((REPO / "config" / "vehicle.yaml").read_text())["vehicle"]) == set(fields)


def _int_aware_outside_inside(entry):
    r = entry.range
    if entry.type == "int":
        return [(r.low - 1, r.low)] + ([(r.high + 1, r.high)] if r.high is not None else [])
    return [_outside_inside(entry)]


@pytest.mark.parametrize("key", [k for k, e in VEHICLE.items() if e.range is not None])
def test_vehicle_just_outside_the_range_is_refused_with_the_schemas_message(key):
    entry = VEHICLE[key]
    for outside, inside in _int_aware_outside_inside(entry):
        with pytest.raises(ConfigError) as err:
            VesselConfig.from_flat_dict({key: outside})
        assert str(err.value) == f"{key}: {entry.error_text()}, got {outside!r}"
        assert VesselConfig.from_flat_dict({key: inside}).to_flat_dict()[key] == inside
    for bad in (math.inf, math.nan):   # a bound is a finite number's
        with pytest.raises(ConfigError) as err:
            VesselConfig.from_flat_dict({key: bad})
        assert str(err.value) == f"{key}: {entry.error_text(bad)}, got {bad}"
        assert "must be a finite number" in str(err.value)   # inf is > 0: no reason (trial 5)


@pytest.mark.parametrize("key", [k for k, e in VEHICLE.items() if e.choices is not None])
def test_vehicle_choices_are_the_schemas(key):
    for choice in VEHICLE[key].choices:
        assert VesselConfig.from_flat_dict({key: choice}).to_flat_dict()[key] == choice
    with pytest.raises(ConfigError, match=r"must be .*, got 'no_such_choice'$"):
        VesselConfig.from_flat_dict({key: "no_such_choice"})


@pytest.mark.parametrize("key, value, message", [
    # the messages of VesselConfig's checks before they came from parameters.yaml, word for word
    ("vehicle.half_beam", 0.0, "vehicle.half_beam: must be > 0 m, got 0.0"),
    ("vehicle.max_forward_thrust", -1.0, "vehicle.max_forward_thrust: must be > 0 N, got -1.0"),
    ("vehicle.max_reverse_thrust", math.inf, "vehicle.max_reverse_thrust: must be a finite number > 0 N, got inf"),   # (inf is > 0: trial 5 N-11)
    ("vehicle.thrust_rate_limit", 0.0, "vehicle.thrust_rate_limit: must be > 0 N/s, got 0.0"),
    ("vehicle.thrust_curve", "cubic", "vehicle.thrust_curve: must be one of ('linear', 'quadratic'), got 'cubic'"),
    ("vehicle.across", "left", "vehicle.river.across: must be 'starboard' or 'port', got 'left'"),
    ("vehicle.origin_north", math.nan, "vehicle.river.origin_north: must be finite, got nan"),
    ("vehicle.downstream_bearing_deg", -math.inf, "vehicle.river.downstream_bearing_deg: must be finite, got -inf"),
])
def test_vehicle_messages_are_unchanged(key, value, message):
    with pytest.raises(ConfigError) as err:
        VesselConfig.from_flat_dict({key: value})
    assert str(err.value) == message


def test_the_doc_table_has_every_mavlink_and_vehicle_key():
    table = schema.markdown()
    for section in schema.NODE_SECTIONS:
        assert schema.section_entries(section), section
        for key, entry in schema.section_entries(section).items():
            assert f"| `{key}` | {', '.join(entry.nodes)} | {entry.type} | {entry.unit} |" in table, key
