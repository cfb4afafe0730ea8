"""The MAVLink vehicle bridge without ROS: telemetry -> model state, tau -> MAVLink commands.

`MavlinkVehicleBridge` owns the MAVLink connection and every decision of the bridge (link state,
time handling, frame conversion, z recovery, multiplier estimate, thrust allocation, saturation,
arming policy). The ROS node `vehicle_bridge_node` moves its results to topics and parameters
in; the tests drive it against the vehicle emulator directly too.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from affine_nh_core import schema
from affine_nh_core.errors import AffineNHError
from affine_nh_core.vessel import (LinkMonitor, VesselConfig, ZRecovery, constraint_residual,
                                   manual_control_from_commands, multiplier_estimate, unwrap_near)

from affine_nh_sim.mavlink_link import (MavlinkUrlError, check_mavlink_url, TelemetryAssembler, TelemetryRejected,
                                        TimeJump, VehicleClock, VehicleSample, mavlink, open_mavlink,
                                        rc_override_channels, rc_override_pwm)

KNOWN_TYPES = {"HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE", "ODOMETRY", "COMMAND_ACK",
               "SYS_STATUS", "STATUSTEXT", "SYSTEM_TIME", "GLOBAL_POSITION_INT", "RC_CHANNELS",
               "SERVO_OUTPUT_RAW", "VFR_HUD", "TIMESYNC", "PARAM_VALUE", "AUTOPILOT_VERSION"}


def _setting(name: str):
    """A BridgeSettings field whose default is parameters.yaml's mavlink.NAME (its one home)."""
    return field(default=schema.default(f"mavlink.{name}"))


@dataclass
class BridgeSettings:
    """Node-specific parameters of the bridge (ROS parameters `mavlink.*`; meaning, unit, default and
    range of each: affine_nh_core/parameters.yaml)."""
    url: str = _setting("url")
    command_rate_hz: float = _setting("command_rate_hz")
    command_message: str = _setting("command_message")
    arm: bool = _setting("arm")
    target_system: int = _setting("target_system")
    target_component: int = _setting("target_component")
    source_system: int = _setting("source_system")
    source_component: int = _setting("source_component")
    heartbeat_timeout: float = _setting("heartbeat_timeout")
    telemetry_timeout: float = _setting("telemetry_timeout")
    command_timeout: float = _setting("command_timeout")
    telemetry_source: str = _setting("telemetry_source")
    max_time_skew: float = _setting("max_time_skew")
    max_time_jump: float = _setting("max_time_jump")
    reconnect_period: float = _setting("reconnect_period")

    def validate(self) -> "BridgeSettings":
        """Reject settings that can never work (ValueError naming the parameter; ranges and choices are
        the schema's); also the check of run_sim.sh --plant mavlink before any node starts."""
        try:
            check_mavlink_url(self.url)   # an impossible URL is not retried
        except MavlinkUrlError as exc:
            raise ValueError(f"mavlink.url: {exc}") from None
        for key in schema.section_entries("mavlink"):
            schema.check(key, getattr(self, key.split(".", 1)[1]))
        return self


@dataclass
class BridgeSample:
    """A model state recovered from one vehicle sample (what becomes a ConstrainedState)."""
    stamp: float                 # local clock (s, same clock as the node's), see VehicleClock
    q: np.ndarray
    q_dot: np.ndarray
    z: np.ndarray
    z_dot: np.ndarray
    multiplier: np.ndarray       # the model's estimate (multiplier_is_estimate = true)
    constraint_residual: np.ndarray
    raw: VehicleSample


@dataclass
class CommandReport:
    """What one command period did (BridgeStatus and the command topic are built from it)."""
    sent: bool                          # a command message went out
    neutral: bool                       # neutral thrust (stale or invalid ControlInput)
    thrust_requested: np.ndarray        # N, [port, starboard], before limits
    thrust_commanded: np.ndarray        # N, after saturation and rate limit
    saturated: bool
    rate_limited: bool
    x: int = 0                          # MANUAL_CONTROL x (-1000..1000)
    r: int = 0                          # MANUAL_CONTROL r
    pwm: tuple = ()                     # (throttle, steering) when RC override
    reason: str = ""


@dataclass
class BridgeCounters:
    rejected_messages: int = 0          # malformed bytes, non-finite telemetry, out-of-order samples
    ignored_messages: int = 0           # well-formed but unexpected types or other systems
    rejected_commands: int = 0          # non-finite / wrong length ControlInput
    saturation_count: int = 0
    time_jumps: int = 0
    telemetry_samples: int = 0
    commands_sent: int = 0
    arm_requests: int = 0
    disarm_requests: int = 0
    last_problem: str = ""


class MavlinkVehicleBridge:
    """Telemetry in, thrust out. Methods take `now` from one local clock (time.time by default)."""
    REPEAT_WARNING_S = 10.0          # s between repeated warnings while a URL cannot be opened

    def __init__(self, model, z0, vessel: VesselConfig, settings: BridgeSettings,
                 log: Callable[[str, str], None] = lambda level, text: print(f"[{level}] {text}")) -> None:
        self.model = model
        self.vessel = vessel.validate()
        self.settings = settings.validate()
        self.log = log
        self.frame = vessel.river_frame()
        self.curve = vessel.curve()
        self.allocation = vessel.allocation()
        self.limiter = vessel.limiter()
        self.z_recovery = ZRecovery(model, z0)
        self.clock = VehicleClock(settings.max_time_jump)
        self.assembler = TelemetryAssembler(settings.telemetry_source, settings.max_time_skew)
        self.monitor = LinkMonitor(settings.heartbeat_timeout, settings.telemetry_timeout)
        self.counters = BridgeCounters()
        self.connection = None
        self.connect_error = ""
        self.connect_failed_since = self.connect_warned = -math.inf
        self.connect_attempts = 0
        self.last_connect_attempt = -math.inf
        self.armed = False
        self.vehicle_type: Optional[int] = None
        self.last_arm_request = -math.inf
        self.tau_applied = np.zeros(model.B(np.zeros(model.n)).shape[1])
        self.theta_previous: Optional[float] = None
        self.last_command_time: Optional[float] = None
        self.last_sample: Optional[BridgeSample] = None
        self.last_raw: Optional[tuple] = None

    # connection ---------------------------------------------------------------------------
    def connect(self, now: float) -> bool:
        """Open the URL if not open (at most once per reconnect_period). True when open."""
        if self.connection is not None:
            return True
        if now - self.last_connect_attempt < self.settings.reconnect_period:
            return False
        self.last_connect_attempt = now
        try:
            self.connection = open_mavlink(self.settings.url, self.settings.source_system,
                                           self.settings.source_component)
        except MavlinkUrlError as exc:
            self._connect_failed(now, str(exc))
            return False
        self.connect_error = ""
        self.log("info", f"MAVLink connection opened: {self.settings.url}")
        return True

    def _connect_failed(self, now: float, error: str) -> None:
        """A new reason is said at once, the same one again every REPEAT_WARNING_S: waiting is never silent."""
        period = self.settings.reconnect_period
        if error != self.connect_error:
            self.log("error", f"{error}; retrying every {period} s, no commands sent")
            self.connect_error, self.connect_failed_since, self.connect_warned = error, now, now
            self.connect_attempts = 0
        self.connect_attempts += 1
        if now - self.connect_warned >= max(self.REPEAT_WARNING_S, period):
            self.connect_warned = now
            self.log("warn", f"still no MAVLink connection: {self.connect_attempts} attempts in "
                             f"{now - self.connect_failed_since:.0f} s ({error}); retrying every {period} s")

    def close(self) -> None:
        if self.connection is not None:
            try:
                self.connection.close()
            except Exception:
                pass
            self.connection = None

    # telemetry ----------------------------------------------------------------------------
    def poll(self, now_fn: Callable[[], float] = time.time, timeout: float = 0.02) -> list[BridgeSample]:
        """Read every waiting message (waiting up to `timeout` for the first); returns new states."""
        if self.connection is None:
            return []
        samples = []
        blocking = timeout > 0.0
        while True:
            try:
                message = self.connection.recv_match(blocking=blocking, timeout=timeout if blocking else None)
            except Exception as exc:   # a socket error or a pymavlink parse failure: count, continue
                self._reject(f"MAVLink receive failed ({type(exc).__name__}: {exc})")
                break
            blocking = False
            if message is None:
                break
            sample = self.handle_message(message, now_fn())
            if sample is not None:
                samples.append(sample)
        return samples

    def receive(self, timeout: float = 0.05):
        """One message from the link (None after `timeout` s); receive errors are counted, not raised."""
        if self.connection is None:
            return None
        try:
            return self.connection.recv_match(blocking=True, timeout=timeout)
        except Exception as exc:   # a socket error or a pymavlink parse failure
            self._reject(f"MAVLink receive failed ({type(exc).__name__}: {exc})")
            time.sleep(min(timeout, 0.05))
            return None

    def handle_message(self, message, now: float) -> Optional[BridgeSample]:
        """Process one received message; returns the new model state when it completes one.

        `last_raw` is set to (stamp, VehicleSample) when the message completed a vehicle sample.
        """
        self.last_raw = None
        kind = message.get_type()
        if kind == "BAD_DATA":
            self._reject(f"malformed MAVLink bytes ({len(getattr(message, 'data', b''))} bytes)")
            return None
        if message.get_srcSystem() != self.settings.target_system:
            self.counters.ignored_messages += 1
            return None
        if kind == "HEARTBEAT":
            if message.type == mavlink.MAV_TYPE_GCS:
                self.counters.ignored_messages += 1
                return None
            self.monitor.heartbeat(now)
            self.vehicle_type = message.type
            armed = bool(message.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if armed != self.armed:
                self.log("info", f"vehicle reports {'ARMED' if armed else 'disarmed'}")
            self.armed = armed
            self.link_up(now)
            return None
        if kind not in TelemetryAssembler.TELEMETRY_TYPES:
            if kind not in KNOWN_TYPES:
                self.counters.ignored_messages += 1
            return None
        try:
            vehicle_sample = self.assembler.add(message)
        except TelemetryRejected as exc:
            self._reject(str(exc))
            return None
        if vehicle_sample is None:
            return None
        try:
            stamp, jumped = self.clock.stamp(vehicle_sample.t_vehicle, now)
        except TimeJump as exc:
            self._reject(str(exc))
            return None
        if jumped:
            self.counters.time_jumps += 1
            self.z_recovery.restart()
            self.log("warn", f"vehicle time jumped (now {vehicle_sample.t_vehicle:.3f} s): clock re-anchored, "
                             f"z integral restarted from its last value")
        gap = None if self.z_recovery.t is None else vehicle_sample.t_vehicle - self.z_recovery.t
        if gap is not None and gap > self.settings.telemetry_timeout:
            # samples were missing for longer than the link timeout: do not integrate across the gap
            self.log("warn", f"telemetry gap of {gap:.3f} s (vehicle time): z integral "
                             f"continues from its last value, the distance travelled in the gap is not observed")
            self.z_recovery.restart()
        self.last_raw = (stamp, vehicle_sample)
        self.monitor.telemetry(now)
        self.link_up(now)
        try:
            sample = self._to_model(stamp, vehicle_sample)
        except (AffineNHError, ValueError, np.linalg.LinAlgError) as exc:
            self._reject(f"telemetry could not be converted to the model: {exc}")
            return None
        self.counters.telemetry_samples += 1
        self.last_sample = sample
        return sample if self.monitor.up else None

    def _to_model(self, stamp: float, raw: VehicleSample) -> BridgeSample:
        q, q_dot = self.frame.ned_to_river(raw.north, raw.east, raw.yaw, raw.v_north, raw.v_east, raw.yaw_rate)
        if self.theta_previous is not None:
            q[2] = unwrap_near(q[2], self.theta_previous)   # theta is continuous, yaw is wrapped
        self.theta_previous = q[2]
        # integrate over vehicle time (the stamps carry the clock-offset estimate, which moves)
        z, z_dot = self.z_recovery.update(raw.t_vehicle, q, q_dot)
        residual = constraint_residual(self.model, q, q_dot)
        multiplier = multiplier_estimate(self.model, q, z_dot, self.tau_applied)
        return BridgeSample(stamp, q, q_dot, z, z_dot, multiplier, residual, raw)

    def _reject(self, text: str) -> None:
        self.counters.rejected_messages += 1
        self.counters.last_problem = text
        # one log line per 50 rejections keeps a flood of garbage from flooding the log
        if self.counters.rejected_messages % 50 == 1:
            self.log("warn", f"rejected: {text} (total rejected {self.counters.rejected_messages})")

    # link -------------------------------------------------------------------------------------
    def link_up(self, now: float) -> bool:
        change = self.monitor.update(now)
        if change:
            self.log("info" if self.monitor.up else "warn", change + ("" if self.monitor.up else
                     ": state publication and commands stopped"))
            if not self.monitor.up:
                self.limiter.reset()
                self.tau_applied[:] = 0.0
        return self.monitor.up

    def send_heartbeat(self, now: float, may_arm: bool = True) -> None:
        """1 Hz GCS heartbeat; and, only when mavlink.arm is true (and `may_arm`), an arm request while disarmed."""
        if self.connection is None:
            return
        try:
            self.connection.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                               mavlink.MAV_STATE_ACTIVE)
            if may_arm and self.settings.arm and self.monitor.up and not self.armed \
                    and now - self.last_arm_request >= 2.0:
                self.last_arm_request = now
                self.counters.arm_requests += 1
                self.log("warn", "mavlink.arm is true: requesting ARM (MAV_CMD_COMPONENT_ARM_DISARM)")
                self.connection.mav.command_long_send(self.settings.target_system, self.settings.target_component,
                                                      mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                      1, 0, 0, 0, 0, 0, 0)
        except OSError as exc:
            self._reject(f"cannot send heartbeat ({exc})")

    def disarm(self) -> bool:
        """Send MAV_CMD_COMPONENT_ARM_DISARM(0) (whatever mavlink.arm says); False when there is no link to send on."""
        if self.connection is None:
            return False
        try:
            self.connection.mav.command_long_send(self.settings.target_system, self.settings.target_component,
                                                  mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
        except OSError as exc:
            self._reject(f"cannot send disarm ({exc})")
            return False
        self.counters.disarm_requests += 1
        self.last_arm_request = -math.inf
        return True

    # commands ---------------------------------------------------------------------------------
    def command(self, now: float, tau: Optional[np.ndarray], reason_if_none: str = "no ControlInput") -> CommandReport:
        """One command period: tau (None = stale/invalid) -> thrusts -> limits -> MAVLink."""
        dt = (1.0 / self.settings.command_rate_hz if self.last_command_time is None
              else min(max(now - self.last_command_time, 0.0), 1.0))
        self.last_command_time = now
        zero = np.zeros(2)
        if not self.link_up(now) or self.connection is None:
            return CommandReport(False, True, zero, zero, False, False,
                                 reason="link down: " + self.monitor.reason(now))
        neutral = tau is None
        if neutral:
            requested = zero
            self.limiter.reset()           # neutral at once, not ramped
            limited_thrust, saturated, rate_limited = zero, False, False
        else:
            try:
                requested = self.allocation.thrusts(self.frame.body_wrench_from_tau(tau))
            except AffineNHError as exc:
                self.counters.rejected_commands += 1
                self.counters.last_problem = str(exc)
                requested = zero
                neutral = True
                reason_if_none = f"invalid ControlInput: {exc}"
                self.limiter.reset()
            limit = self.limiter.step(requested, dt)
            limited_thrust, saturated, rate_limited = limit.commanded, limit.saturated, limit.rate_limited
        u = self.curve.command(limited_thrust)
        x, r = manual_control_from_commands(u)
        # what the vessel will produce from what we send (after the int16 rounding)
        commanded = self.curve.thrust(np.array([x + r, x - r]) / 1000.0)
        self.tau_applied = self.frame.tau_from_body_wrench(self.allocation.wrench(commanded))
        pwm: tuple = ()
        try:
            if self.settings.command_message == "manual_control":
                self.connection.mav.manual_control_send(self.settings.target_system, x, 0, 0, r, 0)
            else:
                throttle, steering = rc_override_pwm(x, r)
                pwm = (throttle, steering)
                self.connection.mav.rc_channels_override_send(self.settings.target_system,
                                                              self.settings.target_component,
                                                              *rc_override_channels(throttle, steering))
        except OSError as exc:
            self._reject(f"cannot send command ({exc})")
            return CommandReport(False, neutral, requested, commanded, saturated, rate_limited, x, r, pwm,
                                 reason=f"send failed: {exc}")
        self.counters.commands_sent += 1
        if saturated or rate_limited:
            self.counters.saturation_count += 1
        return CommandReport(True, neutral, requested, commanded, saturated, rate_limited, x, r, pwm,
                             reason=reason_if_none if neutral else "")
