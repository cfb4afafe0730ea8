"""Run configuration: one YAML format (sections plant / controller / reference / run) for every run,
offline and in ROS (flattened to parameters with the same dotted names: `plant.m`, ...).

Precedence in `load_config`: built-in defaults (the paper's Section 4) < named scenario < YAML
file < overrides.  Unknown keys and out-of-range values raise ConfigError naming the key.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, fields, asdict
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from . import inputs as _inputs
from . import schema
from .controller import ControllerGains
from .errors import ConfigError, AffineNHError
from .resources import check_run_size
from .system_file import check_initial_state, is_system_file, load_system

def yaml_load(text: str):
    """Parse YAML text as the configuration reads it (the one loader: inputs.yaml_load)."""
    return _inputs.yaml_load(text)


SYSTEMS = schema.choices("plant.system")
STREAMS = schema.choices("plant.stream")
INTEGRATORS = schema.choices("plant.integrator")
REFERENCE_TYPES = schema.choices("reference.type")
INPUT_MATRICES = schema.choices("plant.input_matrix")


def _default(key: str):
    """A dataclass field whose default is the schema's (parameters.yaml, the one home of each key)."""
    if isinstance(schema.config_entries()[key].default, list):
        return field(default_factory=lambda: schema.default(key))
    return field(default=schema.default(key))


@dataclass
class PlantConfig:
    """The true (simulated) system and its initial state (meaning, units, ranges: parameters.yaml)."""

    system: str = _default("plant.system")
    m: float = _default("plant.m")
    I: float = _default("plant.I")
    m0: float = _default("plant.m0")
    I0: float = _default("plant.I0")
    stream: str = _default("plant.stream")
    stream_c: float = _default("plant.stream_c")
    river_width: float = _default("plant.river_width")
    input_matrix: str = _default("plant.input_matrix")
    wheel_radius: float = _default("plant.wheel_radius")
    axle_half_width: float = _default("plant.axle_half_width")
    q0: list = _default("plant.q0")
    z0: list = _default("plant.z0")
    z_dot0: list = _default("plant.z_dot0")
    integrator: str = _default("plant.integrator")
    tau_limit: list = _default("plant.tau_limit")
    actuator_time_constant: float = _default("plant.actuator_time_constant")


@dataclass
class ControllerConfig:
    """Gains of eq. (15), (19), (20), the controller's nominal model and the robust options (docs/core.md)."""

    alpha1: float = _default("controller.alpha1")
    alpha2: float = _default("controller.alpha2")
    ks: float = _default("controller.ks")
    k_lambda: float = _default("controller.k_lambda")
    gamma: float = _default("controller.gamma")
    theta_hat0: float = _default("controller.theta_hat0")
    nominal_m: float = _default("controller.nominal_m")
    nominal_I: float = _default("controller.nominal_I")
    singularity_condition_max: float = _default("controller.singularity_condition_max")
    boundary_layer: list = _default("controller.boundary_layer")
    adaptation_dead_zone: float = _default("controller.adaptation_dead_zone")
    theta_hat_max: float = _default("controller.theta_hat_max")
    leakage: float = _default("controller.leakage")
    tau_limit: list = _default("controller.tau_limit")


@dataclass
class ReferenceConfig:
    """Desired motion z_d(t) and multiplier lambda_d; q_d0 starts the q_d path of eq. (7)."""

    type: str = _default("reference.type")
    multiplier_d: list = _default("reference.multiplier_d")
    q_d0: list = _default("reference.q_d0")
    offset: list = _default("reference.offset")
    slope: list = _default("reference.slope")
    amplitude: list = _default("reference.amplitude")
    omega: list = _default("reference.omega")
    phase: list = _default("reference.phase")
    z_d: list = _default("reference.z_d")
    z_start: list = _default("reference.z_start")
    z_end: list = _default("reference.z_end")
    t_start: float = _default("reference.t_start")
    t_end: float = _default("reference.t_end")


@dataclass
class RunSection:
    duration: float = _default("run.duration")
    control_rate_hz: float = _default("run.control_rate_hz")
    integrator_dt: float = _default("run.integrator_dt")
    actuation_delay: float = _default("run.actuation_delay")
    measurement_noise: list = _default("run.measurement_noise")
    seed: int = _default("run.seed")


SECTIONS = {"plant": PlantConfig, "controller": ControllerConfig, "reference": ReferenceConfig, "run": RunSection}

# Named scenarios: flat overrides on top of the defaults (which are the paper's Section 4).
SCENARIOS: dict[str, dict[str, Any]] = {
    "paper": {},
    "paper_heading_b": {"plant.input_matrix": "heading"},
    "wheeled_robot": {
        # a 4 kg robot with a 0.5 kg payload.  The paper's ks = 1 is too low for it: the linear part
        # of the loop, m s^3 + (ks+1)(s^2 + (a1+a2) s + a1 a2), is Hurwitz only if
        # (ks+1)(a1+a2) > m a1 a2 (Routh), i.e. ks > 2 here; ks = 10 gives a wide margin.
        "plant.system": "wheeled_robot", "plant.m": 4.0, "plant.I": 0.5, "plant.m0": 0.5, "plant.I0": 0.05,
        "plant.input_matrix": "differential_drive", "plant.q0": [0.0, 0.0, 0.2], "plant.z0": [0.0, 0.2],
        "plant.z_dot0": [0.0, 0.0], "controller.nominal_m": 4.0, "controller.nominal_I": 0.5,
        "controller.ks": 10.0,
        "reference.type": "sinusoid", "reference.offset": [0.5, 0.0], "reference.slope": [0.5, 0.0],
        "reference.amplitude": [0.0, 0.5], "reference.omega": [1.0, 0.5], "reference.phase": [0.0, 0.0],
        "reference.multiplier_d": [0.0], "reference.q_d0": [0.5, 0.0, 0.0],
    },
    "parabolic_river": {
        "plant.stream": "parabolic", "plant.stream_c": 1.0, "plant.river_width": 10.0,
        "plant.q0": [0.0, 2.0, 0.5], "reference.type": "quintic", "reference.z_start": [0.0, math.pi / 4.0],
        "reference.z_end": [8.0, math.pi / 4.0], "reference.t_start": 0.0, "reference.t_end": 15.0,
        "reference.q_d0": [0.0, 2.0, math.pi / 4.0], "reference.multiplier_d": [0.0],
    },
}


def _kind(section_cls, key):
    for f in fields(section_cls):
        if f.name == key:
            default = f.default if f.default_factory is __import__("dataclasses").MISSING else f.default_factory()
            return type(default)
    return None


def _coerce(key: str, kind, value, from_string: bool = False):
    """Convert a YAML/parameter value to the field's type, or raise ConfigError naming `key`."""
    if from_string and isinstance(value, str) and kind is not str:
        try:
            value = yaml_load(value)
        except yaml.YAMLError as exc:
            raise ConfigError(key, f"cannot parse {_inputs.abbreviate(value)}: {exc}") from None
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"must be a string, got {_inputs.abbreviate(value)}")
        return value
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(key, f"must be a number, got {_inputs.abbreviate(value)}")
        v = float(value)
        if not math.isfinite(v):
            raise ConfigError(key, f"must be finite, got {_inputs.abbreviate(value)}")
        return v
    if kind is int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, f"must be an integer, got {_inputs.abbreviate(value)}")
        return value
    if kind is list:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(key, f"must be a list of numbers, got {_inputs.abbreviate(value)}")
        out = []
        for i, v in enumerate(value):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(key, f"element {i} must be a number, got {_inputs.abbreviate(v)}")
            if not math.isfinite(float(v)):
                raise ConfigError(key, f"element {i} must be finite, got {v!r}")
            out.append(float(v))
        return out
    raise ConfigError(key, "unsupported field type")  # pragma: no cover


@dataclass
class RunConfig:
    """A complete, validated run configuration."""

    plant: PlantConfig = field(default_factory=PlantConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    run: RunSection = field(default_factory=RunSection)
    scenario: str = "paper"

    # ---- conversions ------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """Nested dict {section: {key: value}} (what the YAML file holds)."""
        return {name: asdict(getattr(self, name)) for name in SECTIONS}

    def to_flat_dict(self) -> dict:
        """{"plant.m": 1.0, ...}: the ROS parameter names (lists of floats stay lists, strings stay strings)."""
        return {f"{sec}.{key}": (list(v) if isinstance(v, list) else v)
                for sec, d in self.to_dict().items() for key, v in d.items()}

    @classmethod
    def from_flat_dict(cls, d: Mapping[str, Any], base: "RunConfig | None" = None, scenario: str | None = None) -> "RunConfig":
        """Build from dotted keys (missing keys keep `base`/defaults); validated, errors name the key."""
        cfg = cls.from_dict({}, base=base)
        cfg = _apply_flat(cfg, d, from_string=False)
        if scenario is not None:
            cfg.scenario = scenario
        return cfg.validate()

    @classmethod
    def from_dict(cls, nested: Mapping[str, Any], base: "RunConfig | None" = None) -> "RunConfig":
        """Build from a nested {section: {key: value}} mapping on top of `base` (not yet validated)."""
        cfg = base.copy() if base is not None else cls()
        if nested is None:
            return cfg
        if not isinstance(nested, Mapping):
            raise ConfigError("<top level>", f"must be a mapping of sections {tuple(SECTIONS)}, got {type(nested).__name__}")
        flat = {}
        for sec, body in nested.items():
            if sec not in SECTIONS:
                raise ConfigError(str(sec), f"unknown section (known: {', '.join(SECTIONS)})")
            if body is None:
                continue
            if not isinstance(body, Mapping):
                raise ConfigError(str(sec), f"must be a mapping of keys, got {_inputs.abbreviate(body)}")
            for key, value in body.items():
                flat[f"{sec}.{key}"] = value
        return _apply_flat(cfg, flat, from_string=False)

    def copy(self) -> "RunConfig":
        return RunConfig(PlantConfig(**asdict(self.plant)), ControllerConfig(**asdict(self.controller)),
                         ReferenceConfig(**asdict(self.reference)), RunSection(**asdict(self.run)), self.scenario)

    def to_yaml(self) -> str:
        """The configuration as YAML (one key per line, lists inline), loadable by load_config."""
        lines = []
        for sec, body in self.to_dict().items():
            lines.append(f"{sec}:")
            for key, value in body.items():
                lines.append(f"  {key}: " + yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("\n...").strip())
        return "\n".join(lines) + "\n"

    def save(self, path) -> None:
        from .outputs import write_text
        write_text(path, f"# affine_nh run configuration (scenario: {self.scenario})\n" + self.to_yaml())

    # ---- derived ----------------------------------------------------------------------------
    @property
    def control_period(self) -> float:
        return 1.0 / self.run.control_rate_hz

    @property
    def samples(self) -> int:
        return int(round(self.run.duration * self.run.control_rate_hz))

    # ---- validation -------------------------------------------------------------------------
    def validate(self) -> "RunConfig":
        """Check every key; raise ConfigError naming the first offending key. Returns self.

        The range and choices of each key are parameters.yaml's (schema.check_config); what depends on
        other keys (lengths, plant.input_matrix per system, headings, periods) is checked here."""
        p, c, r, run = self.plant, self.controller, self.reference, self.run
        file_system = is_system_file(p.system)
        if p.system not in SYSTEMS and not file_system:
            raise ConfigError("plant.system", f"must be one of {SYSTEMS} or {schema.config_entries()['plant.system'].also}"
                                              f", got {p.system!r}")
        build_gains(self)  # ControllerGains' own checks first: a gain that is no finite number says so
        schema.check_config(self.to_flat_dict())
        if not file_system and p.input_matrix not in INPUT_MATRICES[p.system]:
            raise ConfigError("plant.input_matrix",
                              f"must be one of {INPUT_MATRICES[p.system]} for {p.system}, got {p.input_matrix!r}")
        definition = load_system(p.system) if file_system else None
        n, m, k = (definition.n, definition.m, definition.n - definition.m) if file_system else (3, 1, 2)
        for key, length in (("q0", n), ("z0", k), ("z_dot0", k)):
            v = getattr(p, key)
            if len(v) != length:
                raise ConfigError(f"plant.{key}", f"must have {length} components for {p.system}, got {len(v)}: {_inputs.abbreviate(v)}")
        if file_system:  # z_i = q_j (model.z_from_q) must agree
            _check_file_system_start(self, definition)
        # z2 = theta for both systems: the initial state must agree
        elif abs(p.z0[1] - p.q0[2]) > 1e-12:
            raise ConfigError("plant.z0", f"z0[1] is the heading and must equal q0[2]={p.q0[2]!r}, got {p.z0[1]!r}")
        # controller
        build_robust_options(self).validate(k, k, c.theta_hat0, 1.0 / run.control_rate_hz
                                            if run.control_rate_hz > 0 else 1.0)  # ConfigError names the key
        _validate_real_loop(self, n, k)
        if file_system:  # M SPD, J^T of rank m, S spanning and S^T B regular at q0 (true and nominal values)
            check_initial_state(definition, p.q0, where="plant.q0", condition_max=c.singularity_condition_max)
        # reference
        if len(r.multiplier_d) != m:
            raise ConfigError("reference.multiplier_d", f"must have {m} components, got {len(r.multiplier_d)}")
        if len(r.q_d0) != n:
            raise ConfigError("reference.q_d0", f"must have {n} components, got {len(r.q_d0)}")
        for key in REFERENCE_KEYS[r.type]:
            if key in ("t_start", "t_end"):
                continue
            if len(getattr(r, key)) != k:
                raise ConfigError(f"reference.{key}", f"must have {k} components, got {len(getattr(r, key))}")
        if r.type == "quintic" and not r.t_end > r.t_start:
            raise ConfigError("reference.t_end", f"must be > reference.t_start={r.t_start!r}, got {r.t_end!r}")
        # z2 = theta: the q_d path of eq. (7) must start on the reference's heading, or it never matches z_d
        heading_d0 = None if file_system else float(build_reference(self).evaluate([0.0])[0][0, 1])
        if file_system:
            _check_file_system_reference(self, definition)
        elif abs(r.q_d0[2] - heading_d0) > 1e-9 * (1.0 + abs(heading_d0)):
            raise ConfigError("reference.q_d0", f"q_d0[2] is the desired heading and must equal z_d(0)[1]="
                                                f"{heading_d0!r} of the reference, got {r.q_d0[2]!r}")
        # run
        Ts = 1.0 / run.control_rate_hz
        ratio = Ts / run.integrator_dt
        if not math.isfinite(ratio) or ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise ConfigError("run.integrator_dt",
                              f"must divide the control period 1/control_rate_hz={Ts:.6g} s, got {run.integrator_dt!r}")
        if self.samples < 1:
            raise ConfigError("run.duration", f"gives no sample at {run.control_rate_hz} Hz: {run.duration!r}")
        check_run_size(self)  # substeps per period, samples, stamps
        return self


def _validate_real_loop(cfg: RunConfig, n: int, r: int) -> None:
    """plant.tau_limit, plant.actuator_time_constant, run.actuation_delay, run.measurement_noise, run.seed."""
    p, run = cfg.plant, cfg.run
    if len(p.tau_limit) not in (1, r) or any(v < 0.0 for v in p.tau_limit):
        raise ConfigError("plant.tau_limit", f"must be 1 or {r} values >= 0 (N, N m; 0 = no limit), got {_inputs.abbreviate(p.tau_limit)}")
    if len(run.measurement_noise) not in (1, 2 * n) or any(v < 0.0 for v in run.measurement_noise):
        raise ConfigError("run.measurement_noise", f"must be 1 or {2 * n} standard deviations >= 0 (q then q'), "
                                                   f"got {_inputs.abbreviate(run.measurement_noise)}")
    if any(v > 0.0 for v in run.measurement_noise) and run.seed < 0:
        raise ConfigError("run.seed", "must be set (an integer >= 0) with run.measurement_noise, so that a noisy "
                                      f"run can be repeated; got {run.seed}")
    delay, dt = run.actuation_delay, run.integrator_dt
    steps = delay / dt if dt > 0 else 0.0
    if not delay >= 0.0 or abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise ConfigError("run.actuation_delay", f"must be >= 0 and a whole number of plant steps run.integrator_dt="
                                                 f"{dt!r} s (the delay is exact, never rounded), got {delay!r}")


REFERENCE_KEYS = {"paper_sinusoid": (), "sinusoid": ("offset", "slope", "amplitude", "omega", "phase"),
                  "constant": ("z_d",), "quintic": ("z_start", "z_end", "t_start", "t_end")}


def unused_keys(cfg: RunConfig) -> dict:
    """{dotted key: why} for the keys this configuration does not read (e.g. reference.offset with
    reference.type paper_sinusoid): a value given for one of them changes nothing."""
    p, r = cfg.plant, cfg.reference
    out = {}
    if is_system_file(p.system):  # the system file gives the parameters, true and nominal
        for key in ("m", "I", "m0", "I0", "stream", "stream_c", "river_width", "input_matrix", "wheel_radius",
                    "axle_half_width"):
            out[f"plant.{key}"] = "plant.system=file:... (the system file gives the model)"
        for key in ("nominal_m", "nominal_I"):
            out[f"controller.{key}"] = "plant.system=file:... (the system file gives the nominal values)"
    elif p.system == "boat_on_river":
        for key in ("wheel_radius", "axle_half_width"):
            out[f"plant.{key}"] = f"plant.system={p.system}"
        if p.stream != "parabolic":
            out["plant.river_width"] = f"plant.stream={p.stream}"
    else:
        for key in ("stream", "stream_c", "river_width"):
            out[f"plant.{key}"] = f"plant.system={p.system}"
    for kind, keys in REFERENCE_KEYS.items():
        for key in keys:
            if key not in REFERENCE_KEYS[r.type]:
                out[f"reference.{key}"] = f"reference.type={r.type}"
    return out


def _apply_flat(cfg: RunConfig, flat: Mapping[str, Any], from_string: bool) -> RunConfig:
    for dotted, value in flat.items():
        if not isinstance(dotted, str) or "." not in dotted:
            raise ConfigError(str(dotted), "must be a dotted key 'section.key'")
        sec, key = dotted.split(".", 1)
        if sec not in SECTIONS:
            raise ConfigError(dotted, f"unknown section {sec!r} (known: {', '.join(SECTIONS)})")
        kind = _kind(SECTIONS[sec], key)
        if kind is None:
            known = ", ".join(f.name for f in fields(SECTIONS[sec]))
            raise ConfigError(dotted, f"unknown key (known in {sec}: {known})")
        setattr(getattr(cfg, sec), key, _coerce(dotted, kind, value, from_string))
    return cfg


def parse_overrides(items: Sequence[str]) -> dict:
    """["controller.ks=2", ...] -> {"controller.ks": "2"} (values parsed later as YAML scalars)."""
    out = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(item, "--set needs KEY=VALUE, e.g. controller.ks=2")
        key, value = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ConfigError(item, "--set has an empty key")
        out[key] = value.strip()
    return out


def load_config(path=None, overrides: Mapping[str, Any] | None = None, scenario: str | None = None) -> RunConfig:
    """Defaults (paper) < scenario < YAML file at `path` < overrides {"section.key": value}.

    String override values (from a command line) are parsed as YAML scalars/lists unless the key
    is a string key.  The result is validated; every error is a ConfigError naming the key."""
    cfg = RunConfig()
    if scenario is not None:
        if scenario not in SCENARIOS:
            raise ConfigError("scenario", f"unknown scenario {scenario!r} (known: {', '.join(SCENARIOS)})")
        cfg = _apply_flat(cfg, SCENARIOS[scenario], from_string=False)
        cfg.scenario = scenario
    if path is not None:
        path = Path(path)
        text = _inputs.read_input_text(path, "config")
        try:
            nested = yaml_load(text)
        except _inputs.DuplicateKeyError as exc:
            raise ConfigError("config", f"{path}: {exc}") from None
        except yaml.YAMLError as exc:
            raise ConfigError("config", f"{path} is not valid YAML: {exc}") from None
        if nested is None:  # an empty file (or comments only) is almost surely a mistake: refused
            raise ConfigError("config", f"{path} is empty (no keys): give a configuration, or leave "
                                          "--config out to run the defaults")
        cfg = RunConfig.from_dict(nested or {}, base=cfg)
        if scenario is None:
            cfg.scenario = path.stem
    if overrides:
        cfg = _apply_flat(cfg, overrides, from_string=True)
    return cfg.validate()


def _check_file_system_start(cfg: RunConfig, definition) -> None:
    """A system file's initial state: z_i = q_j where z_from_q says so."""
    p = cfg.plant
    names = definition.meta["z_names"]
    for i, j in definition.meta["z_from_q"].items():
        i = int(i)
        if abs(p.z0[i] - p.q0[j]) > 1e-12 * (1.0 + abs(p.q0[j])):
            raise ConfigError("plant.z0", f"z0[{i}] is {names[i]} = q[{j}] and must equal q0[{j}]={p.q0[j]!r}, "
                                          f"got {p.z0[i]!r}")


def _check_file_system_reference(cfg: RunConfig, definition) -> None:
    """The q_d path of eq. (7) must start where the reference puts the z components that are coordinates."""
    r = cfg.reference
    z_d0 = build_reference(cfg).evaluate([0.0])[0][0]
    for i, j in definition.meta["z_from_q"].items():
        i = int(i)
        if abs(r.q_d0[j] - z_d0[i]) > 1e-9 * (1.0 + abs(z_d0[i])):
            raise ConfigError("reference.q_d0", f"q_d0[{j}] is {definition.meta['z_names'][i]} and must equal "
                                                f"z_d(0)[{i}]={float(z_d0[i])!r} of the reference, got {r.q_d0[j]!r}")


# ---- builders ---------------------------------------------------------------------------------
def _stream(p: PlantConfig):
    from .boat import LinearStream, ParabolicStream, UniformStream
    if p.stream == "linear":
        return LinearStream(p.stream_c)
    if p.stream == "uniform":
        return UniformStream(p.stream_c)
    return ParabolicStream(p.stream_c, p.river_width)


def _model(p: PlantConfig, m: float, I: float, m0: float, I0: float, nominal: bool = False):
    if is_system_file(p.system):
        return load_system(p.system).model(nominal=nominal)
    if p.system == "boat_on_river":
        from .boat import BoatOnRiver
        return BoatOnRiver(m=m, I=I, m0=m0, I0=I0, stream=_stream(p), input_matrix=p.input_matrix)
    from .wheeled_robot import WheeledMobileRobot
    return WheeledMobileRobot(m=m, I=I, m0=m0, I0=I0, wheel_radius=p.wheel_radius,
                              axle_half_width=p.axle_half_width, input_matrix=p.input_matrix)


def build_model(cfg: RunConfig):
    """The true system (m + m0, I + I0) the plant simulates."""
    p = cfg.plant
    return _model(p, p.m, p.I, p.m0, p.I0)


def build_nominal_model(cfg: RunConfig):
    """The controller's nominal model: nominal_m, nominal_I, no payload; same kinematics and B."""
    return _model(cfg.plant, cfg.controller.nominal_m, cfg.controller.nominal_I, 0.0, 0.0, nominal=True)


def build_plant(cfg: RunConfig, model=None):
    from .plant import ConstrainedPlant
    p = cfg.plant
    return ConstrainedPlant(model or build_model(cfg), p.q0, p.z0, p.z_dot0, cfg.run.integrator_dt, method=p.integrator)


def build_gains(cfg: RunConfig):
    c = cfg.controller
    return ControllerGains(c.alpha1, c.alpha2, c.ks, c.k_lambda, c.gamma, c.theta_hat0).validate()


def build_robust_options(cfg: RunConfig):
    """The controller's RobustOptions from controller.boundary_layer, ... (not yet validated)."""
    from .controller import RobustOptions
    c = cfg.controller
    return RobustOptions(tuple(c.boundary_layer), c.adaptation_dead_zone, c.theta_hat_max, c.leakage,
                         tuple(c.tau_limit))


def build_controller(cfg: RunConfig, nominal_model=None):
    from .controller import AdaptiveController
    return AdaptiveController(nominal_model or build_nominal_model(cfg), build_gains(cfg), cfg.control_period,
                              singularity_condition_max=cfg.controller.singularity_condition_max,
                              options=build_robust_options(cfg))


def build_reference(cfg: RunConfig):
    from .reference import ConstantReference, PaperSinusoid, QuinticPointToPoint, Sinusoid
    r = cfg.reference
    if r.type == "paper_sinusoid":
        return PaperSinusoid(multiplier_d=r.multiplier_d)
    if r.type == "sinusoid":
        return Sinusoid(r.offset, r.amplitude, r.omega, r.phase, r.slope, multiplier_d=r.multiplier_d)
    if r.type == "constant":
        return ConstantReference(r.z_d, multiplier_d=r.multiplier_d)
    return QuinticPointToPoint(r.z_start, r.z_end, r.t_start, r.t_end, multiplier_d=r.multiplier_d)
