"""Vehicle mathematics for a real twin-thruster vessel standing in the plant's place.

Everything the MAVLink vehicle bridge and the vehicle emulator compute that is not message
plumbing: the placement of the model's river frame in the local NED frame, the recovery of z
from measured q and q' (eq. 7), the model's estimate of the multiplier, the twin-thruster
allocation with its thrust curve, limits and rate limits, the first-order thruster lag and the
link-loss state machine. Plain numpy; no ROS and no pymavlink import (see docs/vehicle-bridge.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from affine_nh_core import schema
from affine_nh_core._validate import as_scalar
from affine_nh_core.errors import ConfigError, InvalidInputError
from affine_nh_core.inputs import abbreviate

__all__ = [
    "RiverFrame",
    "wrap_angle",
    "unwrap_near",
    "z_dot_from_q_dot",
    "constraint_residual",
    "multiplier_estimate",
    "ZRecovery",
    "ThrustCurve",
    "TwinThrusterAllocation",
    "ThrusterLimiter",
    "LimitResult",
    "ThrusterLag",
    "LinkMonitor",
    "manual_control_from_commands",
    "commands_from_manual_control",
]


def _finite_vector(name: str, value: Sequence[float], length: Optional[int] = None) -> np.ndarray:
    """Return `value` as a float vector, or raise InvalidInputError naming the quantity."""
    try:
        array = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name}: not a numeric vector ({abbreviate(value)})") from exc
    if length is not None and array.shape[0] != length:
        raise InvalidInputError(f"{name}: expected {length} values, got {array.shape[0]} ({abbreviate(value)})")
    if not np.all(np.isfinite(array)):
        raise InvalidInputError(f"{name}: non-finite value in {array.tolist()}")
    return array


def wrap_angle(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def unwrap_near(angle: float, reference: float) -> float:
    """The representative of `angle` (mod 2 pi) nearest to `reference` (keeps theta continuous)."""
    return reference + wrap_angle(angle - reference)


# --------------------------------------------------------------------------------------------
# Frames
# --------------------------------------------------------------------------------------------

class RiverFrame:
    """The model's river frame (y downstream, x across, theta) placed in the local NED frame.

    Parameters (calibrated on site, see docs/vehicle-bridge.md):
      origin_north, origin_east: the river origin (y = x = 0) in the local NED frame, m.
      downstream_bearing_deg: bearing of the +y (downstream) axis, degrees clockwise from north.
      across: "starboard" when +x points to the right of an observer looking downstream
        (bearing downstream + 90 deg), "port" when it points to the left (downstream - 90 deg).

    With d = (cos b, sin b) the downstream and a = (cos(b + s 90deg), sin(b + s 90deg)) the
    across unit vectors in (north, east), s = +1 (starboard) or -1 (port):
        y = d . (p - o),   x = a . (p - o)                      (rotation + translation)
    The model moves through the water along (sin theta, cos theta) in (y, x) (paper eq. 28,
    q1' = z1' sin q3 + C, q2' = z1' cos q3): theta is measured from +x towards +y. Writing that
    heading in (north, east) and comparing with (cos psi, sin psi) gives
        psi = b + s (pi/2 - theta),   theta = pi/2 - s (psi - b),   theta' = -s psi'.
    Worked example: downstream due east (b = 90 deg), +x to starboard of downstream (s = +1,
    +x points south): theta = pi/4 -> psi = 90 + 90 - 45 = 135 deg (heading south-east, half
    downstream, half across), and theta = pi/2 (straight downstream) -> psi = 90 deg (east).
    """

    def __init__(self, origin_north: float = schema.default("vehicle.origin_north"),
                 origin_east: float = schema.default("vehicle.origin_east"),
                 downstream_bearing_deg: float = schema.default("vehicle.downstream_bearing_deg"),
                 across: str = schema.default("vehicle.across")) -> None:
        for key, value in (("origin_north", origin_north), ("origin_east", origin_east),
                           ("downstream_bearing_deg", downstream_bearing_deg), ("across", across)):
            schema.check(f"vehicle.{key}", value, name=f"vehicle.river.{key}")
        self.origin = np.array([float(origin_north), float(origin_east)])
        self.bearing = math.radians(float(downstream_bearing_deg))
        self.across = across
        self.sign = 1.0 if across == "starboard" else -1.0
        b, s = self.bearing, self.sign
        downstream = np.array([math.cos(b), math.sin(b)])
        across_axis = np.array([math.cos(b + s * math.pi / 2), math.sin(b + s * math.pi / 2)])
        # rows: (y, x) components of a (north, east) vector; orthonormal, its inverse is its transpose
        self.rotation = np.vstack([downstream, across_axis])

    # angles --------------------------------------------------------------------------------
    def theta_from_yaw(self, yaw: float) -> float:
        """theta = pi/2 - s (psi - b), wrapped to [-pi, pi) (the caller unwraps)."""
        return wrap_angle(math.pi / 2 - self.sign * (yaw - self.bearing))

    def yaw_from_theta(self, theta: float) -> float:
        """psi = b + s (pi/2 - theta), wrapped to [-pi, pi) like MAVLink ATTITUDE.yaw."""
        return wrap_angle(self.bearing + self.sign * (math.pi / 2 - theta))

    # positions and velocities ---------------------------------------------------------------
    def ned_to_river(self, north: float, east: float, yaw: float, v_north: float, v_east: float,
                     yaw_rate: float) -> tuple[np.ndarray, np.ndarray]:
        """(q, q_dot) = ([y, x, theta], [y', x', theta']) from local NED telemetry."""
        values = _finite_vector("telemetry (north, east, yaw, v_north, v_east, yaw_rate)",
                                [north, east, yaw, v_north, v_east, yaw_rate], 6)
        y, x = self.rotation @ (values[0:2] - self.origin)
        y_dot, x_dot = self.rotation @ values[3:5]
        theta = self.theta_from_yaw(values[2])
        return np.array([y, x, theta]), np.array([y_dot, x_dot, -self.sign * values[5]])

    def river_to_ned(self, q: Sequence[float], q_dot: Sequence[float]) -> tuple[float, float, float, float, float, float]:
        """(north, east, yaw, v_north, v_east, yaw_rate) from the model's (q, q_dot)."""
        q = _finite_vector("q", q, 3)
        q_dot = _finite_vector("q_dot", q_dot, 3)
        north, east = self.rotation.T @ q[0:2] + self.origin
        v_north, v_east = self.rotation.T @ q_dot[0:2]
        return (float(north), float(east), self.yaw_from_theta(q[2]), float(v_north),
                float(v_east), float(-self.sign * q_dot[2]))

    # forces -----------------------------------------------------------------------------------
    def body_wrench_from_tau(self, tau: Sequence[float]) -> np.ndarray:
        """[surge force X N, yaw moment N N m about body z-down (+ turns to starboard)] from tau.

        tau2 acts on theta and theta' = -s psi', so the body yaw moment is -s tau2; tau1 is the
        surge force (see docs/vehicle-bridge.md for what tau1 means with the paper's B).
        """
        tau = _finite_vector("tau", tau, 2)
        return np.array([tau[0], -self.sign * tau[1]])

    def tau_from_body_wrench(self, wrench: Sequence[float]) -> np.ndarray:
        wrench = _finite_vector("body wrench", wrench, 2)
        return np.array([wrench[0], -self.sign * wrench[1]])


# --------------------------------------------------------------------------------------------
# z recovery, residual and multiplier estimate from measurements
# --------------------------------------------------------------------------------------------

def z_dot_from_q_dot(model, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """z' = S1(q) (q' - eta(q)), S1 = (S^T S)^-1 S^T (eq. 7 solved for z')."""
    S = np.asarray(model.S(q), dtype=float)
    S1 = np.linalg.solve(S.T @ S, S.T)
    return S1 @ (np.asarray(q_dot, dtype=float) - np.asarray(model.eta(q), dtype=float))


def constraint_residual(model, q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """J(q)^T q' - A(q) (eq. 2) at the measured q, q': how well the vessel obeys the model."""
    return np.asarray(model.constraint_residual(q, q_dot), dtype=float)


def multiplier_estimate(model, q: np.ndarray, z_dot: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """The model's multiplier at (q, z') under the applied tau (an estimate, not a measurement).

    z'' from the reduced model, S^T M S z'' = S^T (B tau - M (S' z' + eta') - V q' - G), then
    J lambda = M q'' + V q' + G - B tau (model.reduced_rhs and model.multiplier, the same
    equations the plant integrates). It takes the model's M, V, G and the commanded tau.
    """
    z_dot = [float(v) for v in z_dot]
    tau = [float(v) for v in tau]
    _, z_ddot = model.reduced_rhs(q, z_dot, tau)
    return np.asarray(model.multiplier(q, z_dot, z_ddot, tau), dtype=float)


class ZRecovery:
    """z and z' of eq. (7) from a stream of measured (t, q, q'): the bridge's own integral.

    z' = S1(q)(q' - eta(q)) at every sample. Components of z that are generalized coordinates
    (model.z_from_q; boat: z2 = theta) are read from q; the others (boat: z1, the distance travelled through the
    water, not a function of q) are integrated with the trapezoidal rule from `z0` at the first
    sample. After a gap (link loss, time jump) the integral restarts from its last value: the
    distance travelled during the gap is not observed, and the bridge says so.
    """

    def __init__(self, model, z0: Sequence[float]) -> None:
        self.model = model
        self.k = model.n - model.m
        self.z0 = _finite_vector("z0", z0, self.k)
        self.coordinate_rows = dict(getattr(model, "z_from_q", {}) or {})
        self.reset()

    def reset(self, z0: Optional[Sequence[float]] = None) -> None:
        if z0 is not None:
            self.z0 = _finite_vector("z0", z0, self.k)
        self.z = self.z0.copy()
        self.z_dot = np.zeros(self.k)
        self.t: Optional[float] = None

    def restart(self) -> None:
        """Forget the previous sample (after a gap) but keep the integral's value."""
        self.t = None

    def update(self, t: float, q: np.ndarray, q_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Add one sample; returns (z, z')."""
        t = as_scalar("t", t)
        q = _finite_vector("q", q, self.model.n)
        q_dot = _finite_vector("q_dot", q_dot, self.model.n)
        z_dot = z_dot_from_q_dot(self.model, q, q_dot)
        if self.t is not None:
            dt = t - self.t
            if dt < 0.0:
                raise InvalidInputError(f"t: sample at {t} s is older than the previous one at {self.t} s")
            self.z = self.z + 0.5 * dt * (self.z_dot + z_dot)   # trapezoidal rule
        for i, j in self.coordinate_rows.items():
            self.z[i] = q[j]
        self.t = t
        self.z_dot = z_dot
        return self.z.copy(), z_dot.copy()


# --------------------------------------------------------------------------------------------
# Thrusters
# --------------------------------------------------------------------------------------------

class ThrustCurve:
    """Normalized thruster command u in [-1, 1] <-> thrust in N.

    kind "linear":    T = u F_fwd (u >= 0),   T = u F_rev (u < 0)
    kind "quadratic": T = u^2 F_fwd (u >= 0), T = -u^2 F_rev (u < 0)   (fixed-pitch propeller)
    """

    KINDS = schema.choices("vehicle.thrust_curve")

    def __init__(self, kind: str = schema.default("vehicle.thrust_curve"),
                 max_forward_thrust: float = schema.default("vehicle.max_forward_thrust"),
                 max_reverse_thrust: float = schema.default("vehicle.max_reverse_thrust")) -> None:
        for key, value in (("thrust_curve", kind), ("max_forward_thrust", max_forward_thrust),
                           ("max_reverse_thrust", max_reverse_thrust)):
            schema.check(f"vehicle.{key}", value)
        self.kind = kind
        self.max_forward = float(max_forward_thrust)
        self.max_reverse = float(max_reverse_thrust)

    def thrust(self, u: np.ndarray) -> np.ndarray:
        u = np.clip(np.asarray(u, dtype=float), -1.0, 1.0)
        shape = u if self.kind == "linear" else u * np.abs(u)
        return np.where(shape >= 0.0, shape * self.max_forward, shape * self.max_reverse)

    def command(self, thrust: np.ndarray) -> np.ndarray:
        """Inverse of thrust(), clipped to [-1, 1]."""
        thrust = np.asarray(thrust, dtype=float)
        shape = np.where(thrust >= 0.0, thrust / self.max_forward, thrust / self.max_reverse)
        shape = np.clip(shape, -1.0, 1.0)
        return shape if self.kind == "linear" else np.sign(shape) * np.sqrt(np.abs(shape))


class TwinThrusterAllocation:
    """Body wrench [X surge N, N yaw N m] <-> thrusts [T_port, T_starboard] N.

    Two fixed thrusters parallel to the keel at +-half_beam from the centre line:
        X = T_p + T_s,   N = half_beam (T_p - T_s)    (port pushing turns the bow to starboard)
    """

    def __init__(self, half_beam: float = schema.default("vehicle.half_beam")) -> None:
        schema.check("vehicle.half_beam", half_beam)
        self.half_beam = float(half_beam)

    def thrusts(self, wrench: Sequence[float]) -> np.ndarray:
        X, N = _finite_vector("body wrench", wrench, 2)
        return np.array([0.5 * (X + N / self.half_beam), 0.5 * (X - N / self.half_beam)])

    def wrench(self, thrusts: Sequence[float]) -> np.ndarray:
        port, starboard = _finite_vector("thrusts", thrusts, 2)
        return np.array([port + starboard, self.half_beam * (port - starboard)])


@dataclass
class LimitResult:
    commanded: np.ndarray     # N, after saturation and rate limit
    saturated: bool           # a thrust limit was active
    rate_limited: bool        # a rate limit was active


class ThrusterLimiter:
    """Per-thruster saturation to [-max_reverse, max_forward] and rate limit (N/s)."""

    def __init__(self, max_forward_thrust: float, max_reverse_thrust: float, rate_limit: float,
                 count: int = 2) -> None:
        schema.check("vehicle.thrust_rate_limit", rate_limit)
        self.upper = float(max_forward_thrust)
        self.lower = -float(max_reverse_thrust)
        self.rate_limit = float(rate_limit)
        self.count = count
        self.reset()

    def reset(self) -> None:
        self.previous = np.zeros(self.count)

    def step(self, requested: Sequence[float], dt: float) -> LimitResult:
        requested = _finite_vector("requested thrust", requested, self.count)
        saturated_value = np.clip(requested, self.lower, self.upper)
        max_step = self.rate_limit * max(float(dt), 0.0)
        commanded = np.clip(saturated_value, self.previous - max_step, self.previous + max_step)
        saturated = bool(np.any(saturated_value != requested))
        rate_limited = bool(np.any(commanded != saturated_value))
        self.previous = commanded
        return LimitResult(commanded.copy(), saturated, rate_limited)


class ThrusterLag:
    """First-order thruster dynamics T' = (T_cmd - T) / time_constant, exact over a ZOH step."""

    def __init__(self, time_constant: float, count: int = 2) -> None:
        if not (math.isfinite(float(time_constant)) and float(time_constant) >= 0.0):
            raise ConfigError(f"emulator.thruster_time_constant", f"must be >= 0 s, got {time_constant}")
        self.time_constant = float(time_constant)
        self.thrust = np.zeros(count)

    def step(self, commanded: np.ndarray, dt: float) -> np.ndarray:
        if self.time_constant == 0.0:
            self.thrust = np.asarray(commanded, dtype=float).copy()
        else:
            self.thrust = self.thrust + (1.0 - math.exp(-dt / self.time_constant)) * (commanded - self.thrust)
        return self.thrust.copy()


# --------------------------------------------------------------------------------------------
# MANUAL_CONTROL mixing (skid steering, as ArduPilot Rover and PX4 differential drive mix it)
# --------------------------------------------------------------------------------------------

def manual_control_from_commands(u: Sequence[float]) -> tuple[int, int]:
    """Normalized thruster commands [u_port, u_starboard] -> MANUAL_CONTROL (x, r), -1000..1000.

    The autopilot mixes port = x + r, starboard = x - r (r > 0 yaws to starboard), so
    x = (u_p + u_s) / 2, r = (u_p - u_s) / 2; |u| <= 1 keeps |x| + |r| <= 1000.
    """
    u_port, u_starboard = np.clip(_finite_vector("thruster commands", u, 2), -1.0, 1.0)
    return int(round(500.0 * (u_port + u_starboard))), int(round(500.0 * (u_port - u_starboard)))


def commands_from_manual_control(x: float, r: float) -> np.ndarray:
    """MANUAL_CONTROL (x, r) -> normalized [u_port, u_starboard] (the autopilot's mixer), clipped."""
    return np.clip(np.array([x + r, x - r], dtype=float) / 1000.0, -1.0, 1.0)


# --------------------------------------------------------------------------------------------
# Link loss
# --------------------------------------------------------------------------------------------

class LinkMonitor:
    """Link state from the arrival times of heartbeats and telemetry (local monotonic clock).

    The link is up while a heartbeat arrived within `heartbeat_timeout` and telemetry within
    `telemetry_timeout`. update() returns a sentence when the state changes (for the log).
    """

    def __init__(self, heartbeat_timeout: float = schema.default("mavlink.heartbeat_timeout"),
                 telemetry_timeout: float = schema.default("mavlink.telemetry_timeout")) -> None:
        schema.check("mavlink.heartbeat_timeout", heartbeat_timeout)
        schema.check("mavlink.telemetry_timeout", telemetry_timeout)
        self.heartbeat_timeout = float(heartbeat_timeout)
        self.telemetry_timeout = float(telemetry_timeout)
        self.last_heartbeat: Optional[float] = None
        self.last_telemetry: Optional[float] = None
        self.up = False
        self.losses = 0

    def heartbeat(self, now: float) -> None:
        self.last_heartbeat = now

    def telemetry(self, now: float) -> None:
        self.last_telemetry = now

    def telemetry_age(self, now: float) -> float:
        return math.inf if self.last_telemetry is None else now - self.last_telemetry

    def heartbeat_age(self, now: float) -> float:
        return math.inf if self.last_heartbeat is None else now - self.last_heartbeat

    def reason(self, now: float) -> str:
        if self.last_heartbeat is None:
            return "no heartbeat received yet"
        if self.heartbeat_age(now) > self.heartbeat_timeout:
            return f"no heartbeat for {self.heartbeat_age(now):.2f} s (timeout {self.heartbeat_timeout} s)"
        if self.last_telemetry is None:
            return "no telemetry received yet"
        if self.telemetry_age(now) > self.telemetry_timeout:
            return f"no telemetry for {self.telemetry_age(now):.2f} s (timeout {self.telemetry_timeout} s)"
        return "link up"

    def update(self, now: float) -> Optional[str]:
        up = (self.heartbeat_age(now) <= self.heartbeat_timeout
              and self.telemetry_age(now) <= self.telemetry_timeout)
        if up == self.up:
            return None
        self.up = up
        if up:
            return "link up: heartbeat and telemetry arriving"
        self.losses += 1
        return "link lost: " + self.reason(now)


# --------------------------------------------------------------------------------------------
# Configuration shared by the bridge and the emulator (config/vehicle.yaml, section `vehicle:`)
# --------------------------------------------------------------------------------------------

def _vessel_field(name: str):
    """A VesselConfig field whose default is parameters.yaml's vehicle.NAME (its one home)."""
    return field(default=schema.default(f"vehicle.{name}"))


@dataclass
class VesselConfig:
    """Calibration of the real (or emulated) vessel: river frame placement and thrusters (meaning,
    unit, default and range of each: affine_nh_core/parameters.yaml, section vehicle)."""

    origin_north: float = _vessel_field("origin_north")
    origin_east: float = _vessel_field("origin_east")
    downstream_bearing_deg: float = _vessel_field("downstream_bearing_deg")
    across: str = _vessel_field("across")
    half_beam: float = _vessel_field("half_beam")
    thrust_curve: str = _vessel_field("thrust_curve")
    max_forward_thrust: float = _vessel_field("max_forward_thrust")
    max_reverse_thrust: float = _vessel_field("max_reverse_thrust")
    thrust_rate_limit: float = _vessel_field("thrust_rate_limit")

    FIELDS = tuple(key.split(".", 1)[1] for key in schema.section_entries("vehicle"))

    def validate(self) -> "VesselConfig":
        """Raise ConfigError naming the key of the first invalid field; returns self."""
        self.river_frame()
        self.curve()
        self.allocation()
        self.limiter()
        return self

    def river_frame(self) -> RiverFrame:
        return RiverFrame(self.origin_north, self.origin_east, self.downstream_bearing_deg, self.across)

    def curve(self) -> ThrustCurve:
        return ThrustCurve(self.thrust_curve, self.max_forward_thrust, self.max_reverse_thrust)

    def allocation(self) -> TwinThrusterAllocation:
        return TwinThrusterAllocation(self.half_beam)

    def limiter(self) -> ThrusterLimiter:
        return ThrusterLimiter(self.max_forward_thrust, self.max_reverse_thrust, self.thrust_rate_limit)

    def to_flat_dict(self, prefix: str = "vehicle.") -> dict:
        return {prefix + name: getattr(self, name) for name in self.FIELDS}

    @classmethod
    def from_flat_dict(cls, values: dict, prefix: str = "vehicle.") -> "VesselConfig":
        """From {"vehicle.half_beam": 0.5, ...}; unknown `vehicle.` keys raise ConfigError."""
        kwargs = {}
        for key, value in values.items():
            if not key.startswith(prefix):
                continue
            name = key[len(prefix):]
            if name not in cls.FIELDS:
                raise ConfigError(f"{key}", f"unknown vehicle parameter (known: {', '.join(cls.FIELDS)})")
            default = getattr(cls, name)
            try:
                kwargs[name] = str(value) if isinstance(default, str) else float(value)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"{key}", f"expected a {type(default).__name__}, got {abbreviate(value)}") from exc
        return cls(**kwargs).validate()


def load_vessel_config(path: Optional[str] = None, overrides: Optional[dict] = None) -> VesselConfig:
    """The `vehicle:` section of a YAML file (defaults when path is None), then dotted overrides."""
    values: dict = {}
    if path is not None:
        import yaml
        from .inputs import read_input_text, reason, yaml_load
        try:
            document = yaml_load(read_input_text(path, "vehicle")) or {}
        except ConfigError as exc:
            raise ConfigError(f"{path}", f"cannot read vehicle configuration ({reason(exc)})") from None
        except yaml.YAMLError as exc:
            raise ConfigError(f"{path}", f"not valid YAML ({exc})") from None
        section = document.get("vehicle", {}) if isinstance(document, dict) else None
        if not isinstance(section, dict):
            raise ConfigError(f"{path}", f"`vehicle` must be a mapping")
        values.update({"vehicle." + key: value for key, value in section.items()})
    values.update(overrides or {})
    return VesselConfig.from_flat_dict(values)
