"""Run configuration: config/paper.yaml is Section 4, errors name the key, flat dicts round-trip."""
import math
from pathlib import Path

import pytest

from affine_nh_core.config import (SCENARIOS, RunConfig, build_controller, build_model, build_nominal_model,
                                   build_plant, build_reference, load_config)
from affine_nh_core.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
PAPER_YAML = REPO / "config" / "paper.yaml"


def test_paper_yaml_is_section_4():
    cfg = load_config(PAPER_YAML)
    p, c, r, run = cfg.plant, cfg.controller, cfg.reference, cfg.run
    assert (p.system, p.m, p.I, p.m0, p.I0, p.stream, p.stream_c, p.input_matrix) == (
        "boat_on_river", 1.0, 1.0, 0.1, 0.1, "linear", 1.0, "paper")
    assert p.z0 == [0.5, 0.5] and p.z_dot0 == [0.5, 0.5] and p.q0[2] == 0.5
    assert (c.alpha1, c.alpha2, c.ks, c.k_lambda, c.gamma, c.theta_hat0, c.nominal_m, c.nominal_I) == (
        1.0, 2.0, 1.0, 2.0, 10.0, 1.0, 1.0, 1.0)
    assert r.type == "paper_sinusoid" and r.multiplier_d == [5.0]
    assert r.q_d0 == pytest.approx([-1.0, 0.0, math.pi / 4], abs=1e-15)
    assert (run.duration, run.control_rate_hz, run.integrator_dt) == (20.0, 1000.0, 0.001)
    # the built-in defaults and the paper scenario are the same configuration
    assert cfg.to_flat_dict() == RunConfig().to_flat_dict() == load_config(scenario="paper").to_flat_dict()
    assert cfg.scenario == "paper" and cfg.samples == 20000


def test_builders_follow_the_config():
    cfg = load_config(scenario="paper")
    model, nominal = build_model(cfg), build_nominal_model(cfg)
    assert model.params() == pytest.approx({"mass": 1.1, "inertia": 1.1})
    assert nominal.params() == {"mass": 1.0, "inertia": 1.0}
    assert build_plant(cfg).integrator_dt == 0.001
    assert build_controller(cfg).control_period == 0.001
    assert build_reference(cfg).sample(0.0).z_d[0] == pytest.approx(2.0)


@pytest.mark.parametrize("key, value", [
    ("controller.alpha1", 0.5), ("controller.alpha2", 1.0), ("controller.ks", 0.0), ("controller.gamma", 0.0),
    ("controller.k_lambda", -1.0), ("controller.nominal_m", 0.0), ("controller.nominal_I", -1.0),
    ("controller.singularity_condition_max", 0.5), ("controller.alpha1", "abc"), ("controller.ks", ".nan"),
    ("plant.m", 0.0), ("plant.I", -1.0), ("plant.m0", -0.1), ("plant.I0", "-1"), ("plant.stream", "tidal"),
    ("plant.system", "submarine"), ("plant.input_matrix", "differential_drive"), ("plant.integrator", "euler"),
    ("plant.river_width", 0.0), ("plant.q0", [0.0, 0.5]), ("plant.z0", [0.5]), ("plant.z_dot0", [0.5, 0.5, 1.0]),
    ("plant.z0", [0.5, 0.6]), ("plant.q0", "[0, a, 0.5]"), ("plant.wheel_radius", 0.0),
    ("reference.type", "spiral"), ("reference.multiplier_d", [5.0, 1.0]), ("reference.q_d0", [0.0]),
    ("run.duration", 0.0), ("run.duration", -1.0), ("run.control_rate_hz", 0.0), ("run.integrator_dt", 0.0),
    ("run.integrator_dt", 0.0003), ("run.integrator_dt", 0.002), ("run.control_rate_hz", "inf"),
])
def test_out_of_range_values_name_the_key(key, value):
    with pytest.raises(ConfigError) as err:
        load_config(overrides={key: value})
    assert err.value.key == key, str(err.value)
    assert str(err.value).startswith(key + ":")


def test_reference_parameters_checked_for_the_selected_type():
    with pytest.raises(ConfigError, match=r"^reference.offset:"):
        load_config(overrides={"reference.type": "sinusoid", "reference.offset": [1.0]})
    with pytest.raises(ConfigError, match=r"^reference.t_end:"):
        load_config(overrides={"reference.type": "quintic", "reference.t_end": -1.0})
    load_config(overrides={"reference.offset": [1.0]})  # unused by paper_sinusoid: accepted


def test_unknown_keys_and_sections(tmp_path):
    with pytest.raises(ConfigError, match=r"^plant.mass: unknown key"):
        load_config(overrides={"plant.mass": 1.0})
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant:\n  m: 1.0\n  colour: red\n")
    with pytest.raises(ConfigError, match=r"^plant.colour: unknown key"):
        load_config(bad)
    bad.write_text("plants:\n  m: 1.0\n")
    with pytest.raises(ConfigError, match=r"^plants: unknown section"):
        load_config(bad)
    bad.write_text("plant: [1, 2\n")
    with pytest.raises(ConfigError, match=r"^config: .* not valid YAML"):
        load_config(bad)
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="top level"):
        load_config(bad)
    with pytest.raises(ConfigError, match=r"^config: cannot read"):
        load_config(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match=r"^scenario:"):
        load_config(scenario="moon")
    with pytest.raises(ConfigError, match=r"^ks:"):
        load_config(overrides={"ks": 1.0})


def test_file_overrides_and_precedence(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text("controller:\n  ks: 3\nrun:\n  duration: 5\n")
    cfg = load_config(f, overrides={"controller.ks": "4", "plant.q0": "[0, 1, 0.5]", "plant.stream": "uniform"},
                      scenario="paper_heading_b")
    assert cfg.controller.ks == 4.0 and isinstance(cfg.controller.ks, float)
    assert cfg.run.duration == 5.0 and cfg.plant.q0 == [0.0, 1.0, 0.5]
    assert cfg.plant.stream == "uniform" and cfg.plant.input_matrix == "heading"
    assert cfg.scenario == "paper_heading_b"
    assert load_config(f).scenario == "mine"


def test_flat_dict_round_trip_and_types():
    for name in SCENARIOS:
        cfg = load_config(scenario=name)
        flat = cfg.to_flat_dict()
        assert all("." in k for k in flat)
        for k, v in flat.items():
            assert isinstance(v, (float, str, list)) or (k == "run.seed" and type(v) is int), k
            if isinstance(v, list):
                assert v and all(isinstance(x, float) for x in v), k
        back = RunConfig.from_flat_dict(flat)
        assert back.to_flat_dict() == flat
    assert {"plant.m", "plant.I", "plant.m0", "plant.I0", "plant.stream", "plant.input_matrix", "plant.z0",
            "plant.z_dot0", "plant.q0", "controller.alpha1", "controller.alpha2", "controller.ks",
            "controller.k_lambda", "controller.gamma", "controller.theta_hat0", "controller.nominal_m",
            "controller.nominal_I", "reference.type", "reference.multiplier_d", "run.duration",
            "run.control_rate_hz", "run.integrator_dt"} <= set(RunConfig().to_flat_dict())
    with pytest.raises(ConfigError, match=r"^controller.alpha1:"):
        RunConfig.from_flat_dict({"controller.alpha1": 0.1})
    with pytest.raises(ConfigError, match=r"^run.speed:"):
        RunConfig.from_flat_dict({"run.speed": 1.0})
    partial = RunConfig.from_flat_dict({"controller.ks": 2})
    assert partial.controller.ks == 2.0 and partial.plant.m == 1.0


def test_yaml_dump_reloads(tmp_path):
    cfg = load_config(scenario="parabolic_river", overrides={"controller.gamma": 7.5})
    cfg.save(tmp_path / "c.yaml")
    assert load_config(tmp_path / "c.yaml").to_flat_dict() == cfg.to_flat_dict()


def test_exponent_notation_is_a_number_in_files_and_overrides(tmp_path):
    # YAML 1.1 (PyYAML's safe_load) reads 1e-4 as the string '1e-4'; a config must read it as a number
    cfg = load_config(overrides={"run.integrator_dt": "1e-4", "controller.ks": "2E0", "plant.q0": "[-1e0, 0, 0.5]"})
    assert cfg.run.integrator_dt == 1e-4 and cfg.controller.ks == 2.0 and cfg.plant.q0 == [-1.0, 0.0, 0.5]
    f = tmp_path / "exp.yaml"
    f.write_text("run:\n  integrator_dt: 5e-4\ncontroller:\n  gamma: 1e1\n")
    cfg = load_config(f)
    assert cfg.run.integrator_dt == 5e-4 and cfg.controller.gamma == 10.0
    with pytest.raises(ConfigError, match=r"^controller.ks: must be finite"):
        load_config(overrides={"controller.ks": "1e400"})


def test_desired_path_must_start_on_the_reference_heading():
    # q_d of eq. (7) integrates theta_d' = z_d2' from q_d0: a q_d0 heading off z_d2(0) gives a q_d that
    # never matches z_d (a silently wrong desired path in plots and on /desired_path)
    with pytest.raises(ConfigError, match=r"^reference.q_d0: .*z_d\(0\)"):
        load_config(overrides={"reference.q_d0": [0.0, 0.0, 2.0]})
    with pytest.raises(ConfigError, match=r"^reference.q_d0:"):
        load_config(overrides={"reference.type": "constant", "reference.z_d": [1.0, 0.3]})
    cfg = load_config(overrides={"reference.type": "constant", "reference.z_d": [1.0, 0.3],
                                 "reference.q_d0": [0.0, 0.0, 0.3]})
    assert cfg.reference.q_d0[2] == 0.3
    for name in SCENARIOS:
        load_config(scenario=name)
