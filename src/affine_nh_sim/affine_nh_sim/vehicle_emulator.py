"""vehicle_emulator: the boat of affine_nh_core behind a MAVLink endpoint, as an autopilot shows it.

A plain process (pymavlink + affine_nh_core, no ROS). It sends HEARTBEAT at 1 Hz and telemetry
(LOCAL_POSITION_NED + ATTITUDE, or ODOMETRY) at a configurable rate with optional sensor noise
and latency; it takes MANUAL_CONTROL (or RC_CHANNELS_OVERRIDE) in, mixes it into port/starboard
commands the way a skid-steering autopilot does, turns them into thrust with the vessel's thrust
curve, saturation and first-order lag, and drives a ConstrainedPlant with tau. The river frame
is placed in NED by the same `vehicle.*` parameters the bridge uses. Run: scripts/vehicle_emulator.sh.

Physics note (docs/vehicle-bridge.md): the plant is the configured BoatOnRiver. With the paper's
input matrix, tau1 enters as B tau along (cos theta, sin theta) in (y, x), not along the heading;
the emulator integrates exactly the model the controller assumes, so the two thrusters realise
tau through B. With `plant.input_matrix: heading` the thrust acts along the keel (B = S).
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import select
import signal
import sys
import time
from typing import Optional

import numpy as np

from affine_nh_core.config import yaml_load
from affine_nh_core.errors import AffineNHError, ConfigError
from affine_nh_core.vessel import (ThrusterLag, VesselConfig, commands_from_manual_control,
                                   load_vessel_config)

from affine_nh_sim.mavlink_link import MavlinkUrlError, manual_from_rc_pwm, mavlink, open_mavlink
from affine_nh_sim.mavlink_link import RC_STEERING_CHANNEL, RC_THROTTLE_CHANNEL, UINT16_MAX


def parse_args(argv=None) -> argparse.Namespace:
    # the usage names the command typed: vehicle_emulator.sh sets AFFINE_NH_PROG (as lifecycle.sh does)
    parser = argparse.ArgumentParser(prog=os.environ.get("AFFINE_NH_PROG", "vehicle_emulator"),
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", default="udpout:127.0.0.1:14650",
                        help="MAVLink endpoint (default udpout:127.0.0.1:14650, where the bridge listens)")
    parser.add_argument("--config", default=None, help="run configuration YAML (default: config/paper.yaml)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a run configuration key, e.g. plant.m0=0.2 (repeatable)")
    parser.add_argument("--vehicle-config", default=None, help="vessel YAML (default: config/vehicle.yaml values)")
    parser.add_argument("--vehicle-set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a vessel key, e.g. vehicle.half_beam=0.4 (repeatable)")
    parser.add_argument("--telemetry-rate", type=float, default=50.0, help="Hz (default 50)")
    parser.add_argument("--physics-rate", type=float, default=None,
                        help="Hz of the plant steps, a multiple of the telemetry rate (default: the multiple "
                             "nearest 200, i.e. 200 at 50 Hz telemetry)")
    parser.add_argument("--telemetry-phase", type=float, default=0.0,
                        help="samples at this fraction of the telemetry period past the wall-clock grid "
                             "(default 0, like plant_node; a controller_node timer fires at timer_phase)")
    parser.add_argument("--telemetry", choices=("local_position", "odometry"), default="local_position",
                        help="LOCAL_POSITION_NED + ATTITUDE (default) or ODOMETRY")
    parser.add_argument("--noise-position", type=float, default=0.0, help="m, std of north/east noise")
    parser.add_argument("--noise-velocity", type=float, default=0.0, help="m/s, std of velocity noise")
    parser.add_argument("--noise-yaw", type=float, default=0.0, help="rad, std of yaw noise")
    parser.add_argument("--noise-yaw-rate", type=float, default=0.0, help="rad/s, std of yaw-rate noise")
    parser.add_argument("--seed", type=int, default=1, help="noise seed (an integer >= 0)")
    parser.add_argument("--latency", type=float, default=0.0, help="s, telemetry delivery delay")
    parser.add_argument("--thruster-time-constant", type=float, default=0.02,
                        help="s, first-order thruster lag (default 0.02; see docs/vehicle-bridge.md for its effect)")
    parser.add_argument("--command-timeout", type=float, default=1.0,
                        help="s without MANUAL_CONTROL -> thrust 0 (the autopilot's failsafe)")
    parser.add_argument("--start-disarmed", action="store_true",
                        help="start disarmed: thrust only after MAV_CMD_COMPONENT_ARM_DISARM")
    parser.add_argument("--no-hold", action="store_true",
                        help="do not hold the vessel at q0 until the first non-neutral command")
    parser.add_argument("--duration", type=float, default=0.0, help="s, stop after (0: run until killed)")
    parser.add_argument("--record", default=None, help="write the true state and events as JSON lines")
    parser.add_argument("--system-id", type=int, default=1, help="MAVLink system id, 1..255 (default 1)")
    parser.add_argument("--component-id", type=int, default=1, help="MAVLink component id, 1..255 (default 1)")
    args = parser.parse_args(argv)
    explicit_physics = args.physics_rate is not None
    if not explicit_physics:
        args.physics_rate = 200.0
    for name, low in (("telemetry_rate", 0.0), ("physics_rate", 0.0), ("thruster_time_constant", None),
                      ("command_timeout", 0.0), ("duration", None), ("telemetry_phase", None)):
        value = getattr(args, name)
        if not math.isfinite(value) or (low is not None and value <= low) or (low is None and value < 0.0):
            parser.error(f"--{name.replace('_', '-')} must be a finite number {'> 0' if low is not None else '>= 0'}, "
                         f"got {value!r}")
    _check_rates_and_ids(parser, args, explicit_physics)
    return args


def _check_rates_and_ids(parser: argparse.ArgumentParser, args: argparse.Namespace, explicit_physics: bool) -> None:
    """The checks argparse types cannot express: one line on stderr and exit 2 (no usage block)."""
    def refuse(message: str) -> None:
        parser.exit(2, f"{parser.prog}: {message}\n")
    if explicit_physics:
        ratio = args.physics_rate / args.telemetry_rate
        if not math.isfinite(ratio) or round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            refuse(f"--physics-rate must be a multiple of --telemetry-rate ({args.telemetry_rate:g} Hz), "
                   f"got {args.physics_rate:g}")
    if args.seed < 0:
        refuse(f"--seed must be an integer >= 0, got {args.seed}")
    for flag, value in (("--system-id", args.system_id), ("--component-id", args.component_id)):
        if not 1 <= value <= 255:   # a uint8 on the wire; 0 addresses all systems/components (broadcast)
            refuse(f"{flag} must be 1..255 (0 is MAVLink's broadcast id), got {value}")


def _overrides(pairs) -> dict:
    result = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise SystemExit(f"vehicle_emulator: --set/--vehicle-set expects KEY=VALUE, got {pair!r}")
        try:
            result[key.strip()] = yaml_load(value)  # the configuration's own parser (YAML 1.2 floats: 1e-4)
        except Exception:
            result[key.strip()] = value
    return result


def _vessel_overrides(pairs) -> dict:
    """--vehicle-set pairs; a key without the `vehicle.` prefix is refused (it would be ignored)."""
    result = _overrides(pairs)
    for key in result:
        if not key.startswith("vehicle."):
            hint = f"did you mean vehicle.{key}? " if key in VesselConfig.FIELDS else ""
            raise ConfigError(key, f"unknown vehicle parameter; {hint}keys are vehicle.NAME "
                                   f"(known: {', '.join(VesselConfig.FIELDS)})")
    return result


class VehicleEmulator:
    """The emulated vessel: plant + thrusters + MAVLink endpoint (step() once per physics tick)."""

    def __init__(self, args: argparse.Namespace) -> None:
        from affine_nh_core.config import build_model, build_plant, load_config
        self.args = args
        self.config = load_config(args.config, overrides=_overrides(args.set))
        self.vessel: VesselConfig = load_vessel_config(args.vehicle_config, _vessel_overrides(args.vehicle_set))
        self.model = build_model(self.config)
        self.plant = build_plant(self.config)
        self.initial = self.plant.state
        self.frame = self.vessel.river_frame()
        self.curve = self.vessel.curve()
        self.allocation = self.vessel.allocation()
        self.lag = ThrusterLag(args.thruster_time_constant)
        if args.telemetry_rate <= 0 or args.physics_rate <= 0:
            raise SystemExit("vehicle_emulator: --telemetry-rate and --physics-rate must be > 0")
        for name in ("noise_position", "noise_velocity", "noise_yaw", "noise_yaw_rate", "latency"):
            value = getattr(args, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise SystemExit(f"vehicle_emulator: --{name.replace('_', '-')} must be a finite value >= 0, got {value!r}")
        self.ticks_per_telemetry = max(1, int(round(args.physics_rate / args.telemetry_rate)))
        self.dt = 1.0 / (args.telemetry_rate * self.ticks_per_telemetry)
        self.rng = np.random.default_rng(args.seed)
        self.armed = not args.start_disarmed
        self.held = not args.no_hold
        self.u_command = np.zeros(2)            # normalized [port, starboard] from the last command
        self.last_command_wall: Optional[float] = None
        self.failsafe = False
        self.outbox: collections.deque = collections.deque()
        self.counts = collections.Counter()
        self.record = open(args.record, "w", encoding="utf-8", buffering=1) if args.record else None
        self.connection = open_mavlink(args.url, args.system_id, args.component_id)
        self.boot_wall = time.time()
        self.sim_time = 0.0                     # s since boot (time_boot_ms)
        self.tick = 0

    # ---------------------------------------------------------------------------------------
    def log(self, text: str) -> None:
        print(f"vehicle_emulator: {text}", flush=True)

    def write(self, **entry) -> None:
        if self.record is not None:
            self.record.write(json.dumps(entry) + "\n")

    def receive(self, wall: float) -> None:
        while True:
            try:
                message = self.connection.recv_match(blocking=False)
            except Exception as exc:
                self.counts["receive_errors"] += 1
                self.log(f"receive error ({type(exc).__name__}: {exc})")
                return
            if message is None:
                return
            kind = message.get_type()
            self.counts[kind] += 1
            if kind == "BAD_DATA":
                continue
            if kind == "HEARTBEAT":
                if self.counts[kind] == 1:
                    self.log(f"heartbeat from system {message.get_srcSystem()} (type {message.type})")
            elif kind == "MANUAL_CONTROL":
                if message.target != self.args.system_id:
                    self.counts["MANUAL_CONTROL_other_target"] += 1
                    continue
                self._command(commands_from_manual_control(message.x, message.r), wall, message.x, message.r)
            elif kind == "RC_CHANNELS_OVERRIDE":
                if message.target_system != self.args.system_id:
                    continue
                throttle = getattr(message, f"chan{RC_THROTTLE_CHANNEL}_raw")
                steering = getattr(message, f"chan{RC_STEERING_CHANNEL}_raw")
                if throttle in (0, UINT16_MAX) or steering in (0, UINT16_MAX):
                    continue
                x, r = manual_from_rc_pwm(throttle, steering)
                self._command(commands_from_manual_control(x, r), wall, x, r)
            elif kind == "COMMAND_LONG":
                # u: the command held when it came (a disarm after a neutral command shows [0, 0])
                self.write(event="command_long", wall=wall, t=self.sim_time, command=int(message.command),
                           param1=float(message.param1), source_system=message.get_srcSystem(),
                           u=self.u_command.tolist())
                result = mavlink.MAV_RESULT_UNSUPPORTED
                if message.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                    self.armed = message.param1 > 0.5
                    self.counts["arm_requests" if self.armed else "disarm_requests"] += 1
                    self.log(f"{'ARMED' if self.armed else 'disarmed'} by COMMAND_LONG from system {message.get_srcSystem()}")
                    result = mavlink.MAV_RESULT_ACCEPTED
                self.connection.mav.command_ack_send(message.command, result)

    def _command(self, u: np.ndarray, wall: float, x: float, r: float) -> None:
        self.u_command = u
        self.last_command_wall = wall
        if self.failsafe:
            self.failsafe = False
            self.log("commands resumed")
        if self.held and (x != 0 or r != 0) and self.armed:
            self.held = False
            self.plant.reset(self.initial.q, self.initial.z, self.initial.z_dot, t0=self.sim_time)
            self.log(f"released at t = {self.sim_time:.3f} s from q0 = {self.initial.q.tolist()}, "
                     f"z0 = {self.initial.z.tolist()}, z_dot0 = {self.initial.z_dot.tolist()}")
            self.write(event="release", wall=wall, t=self.sim_time)

    # ---------------------------------------------------------------------------------------
    def physics(self, wall: float, duration: float) -> None:
        """Advance the vessel by `duration` s with the thrust held (called up to each event)."""
        if duration <= 1e-9:
            return
        if self.last_command_wall is not None and wall - self.last_command_wall > self.args.command_timeout:
            if not self.failsafe:
                self.failsafe = True
                self.log(f"no command for {self.args.command_timeout} s: failsafe, thrust 0")
            self.u_command = np.zeros(2)
        u = self.u_command if self.armed else np.zeros(2)
        thrust = self.lag.step(self.curve.thrust(u), duration)
        self.thrust = thrust
        self.tau = self.frame.tau_from_body_wrench(self.allocation.wrench(thrust))
        if self.held:
            self.plant.reset(self.initial.q, self.initial.z, self.initial.z_dot, t0=self.sim_time + duration)
        else:
            try:
                self.plant.advance(self.tau, duration)
            except AffineNHError as exc:
                self.log(f"plant step rejected ({exc}); state held")
        self.sim_time += duration

    def telemetry(self, wall: float) -> None:
        state = self.plant.state
        q = state.q
        q_dot = np.zeros(3) if self.held else state.q_dot    # a held vessel is at rest
        north, east, yaw, v_north, v_east, yaw_rate = self.frame.river_to_ned(q, q_dot)
        a = self.args
        north += a.noise_position * self.rng.standard_normal()
        east += a.noise_position * self.rng.standard_normal()
        v_north += a.noise_velocity * self.rng.standard_normal()
        v_east += a.noise_velocity * self.rng.standard_normal()
        yaw = math.remainder(yaw + a.noise_yaw * self.rng.standard_normal(), 2 * math.pi)
        yaw_rate += a.noise_yaw_rate * self.rng.standard_normal()
        boot_ms = int(round(self.sim_time * 1000.0)) & 0xFFFFFFFF
        mav = self.connection.mav
        if a.telemetry == "local_position":
            messages = [mav.local_position_ned_encode(boot_ms, north, east, 0.0, v_north, v_east, 0.0),
                        mav.attitude_encode(boot_ms, 0.0, 0.0, yaw, 0.0, 0.0, yaw_rate)]
        else:
            c, s = math.cos(yaw / 2), math.sin(yaw / 2)
            v_fwd = math.cos(yaw) * v_north + math.sin(yaw) * v_east
            v_right = -math.sin(yaw) * v_north + math.cos(yaw) * v_east
            nan_cov = [float("nan")] + [0.0] * 20
            messages = [mav.odometry_encode(int(round(self.sim_time * 1e6)), mavlink.MAV_FRAME_LOCAL_NED,
                                            mavlink.MAV_FRAME_BODY_FRD, north, east, 0.0, [c, 0.0, 0.0, s],
                                            v_fwd, v_right, 0.0, 0.0, 0.0, yaw_rate, nan_cov, nan_cov, 0,
                                            mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)]
        due = wall + a.latency
        for message in messages:
            self.outbox.append((due, message))
        self.write(event="state", wall=wall, t=self.sim_time, held=self.held, q=q.tolist(),
                   q_dot=np.asarray(q_dot).tolist(), z=state.z.tolist(),
                   z_dot=(np.zeros(2) if self.held else state.z_dot).tolist(),
                   multiplier=state.multiplier.tolist(), tau=self.tau.tolist(), thrust=self.thrust.tolist(),
                   u=self.u_command.tolist(), armed=self.armed)

    def heartbeat(self) -> None:
        base_mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if self.armed:
            base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self.connection.mav.heartbeat_send(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_GENERIC,
                                           base_mode, 0, status)

    def flush(self, wall: float) -> None:
        while self.outbox and self.outbox[0][0] <= wall:
            _, message = self.outbox.popleft()
            try:
                self.connection.mav.send(message)
            except OSError as exc:   # nobody listening yet (udpout to a closed port): keep going
                self.counts["send_errors"] += 1
                if self.counts["send_errors"] % 500 == 1:
                    self.log(f"cannot send telemetry ({exc}); continuing")

    # ---------------------------------------------------------------------------------------
    def run(self) -> None:
        self.log(f"{self.model.name} on {self.args.url}: telemetry {self.args.telemetry} at "
                 f"{self.args.telemetry_rate:g} Hz, physics {1.0 / self.dt:g} Hz, noise "
                 f"pos {self.args.noise_position} m, vel {self.args.noise_velocity} m/s, yaw "
                 f"{self.args.noise_yaw} rad, yaw rate {self.args.noise_yaw_rate} rad/s, latency "
                 f"{self.args.latency} s, {'armed' if self.armed else 'DISARMED'}, "
                 f"{'holding at q0 until the first command' if self.held else 'free'}")
        self.thrust = np.zeros(2)
        self.tau = np.zeros(2)
        # Telemetry samples on the wall-clock grid of its period (at --telemetry-phase, default 0, like
        # plant_node in realtime mode), so that a controller timer at timer_phase sees each sample at a
        # fixed delay of (timer_phase - telemetry_phase) periods.
        period = 1.0 / self.args.telemetry_rate
        wall = time.time()
        offset = (self.args.telemetry_phase % 1.0) * period
        time.sleep((offset - wall % period) % period)
        start = time.monotonic()
        next_heartbeat = 0.0
        stop = {"now": False}
        signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
        signal.signal(signal.SIGINT, lambda *_: stop.update(now=True))
        sockets = [self.connection.port] if hasattr(self.connection, "port") else []
        try:
            while not stop["now"]:
                # Wait for the next tick, but wake on an incoming message: the physics is advanced
                # to the arrival time and the new command takes effect at once (no tick quantisation).
                target = start + self.tick * self.dt
                now = time.monotonic()
                if now - target > 0.5:             # overloaded machine: do not race through the missed ticks,
                    self.counts["overruns"] += 1   # but let the vessel and its boot clock run on (one physics
                    self.tick += int((now - target) / self.dt)   # step over the gap): a paused clock made
                    target = start + self.tick * self.dt         # every later sample look that much older
                while now < target and not stop["now"]:
                    readable = select.select(sockets, [], [], target - now)[0] if sockets else time.sleep(target - now)
                    now = time.monotonic()
                    if readable:
                        self.physics(time.time(), max(0.0, min(now - start, self.tick * self.dt) - self.sim_time))
                        self.receive(time.time())
                self.physics(time.time(), max(0.0, self.tick * self.dt - self.sim_time))
                wall = time.time()
                self.receive(wall)
                if self.tick % self.ticks_per_telemetry == 0:
                    self.telemetry(wall)
                if self.sim_time >= next_heartbeat:
                    self.heartbeat()
                    next_heartbeat += 1.0
                self.flush(wall)
                self.tick += 1
                if self.args.duration > 0 and self.sim_time >= self.args.duration:
                    break
        finally:
            summary = {k: int(v) for k, v in self.counts.items()}
            self.write(event="summary", wall=time.time(), t=self.sim_time, counts=summary, armed=self.armed)
            self.log(f"stopped at t = {self.sim_time:.2f} s; received {summary}")
            if self.record is not None:
                self.record.close()
            self.connection.close()


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        emulator = VehicleEmulator(args)
    except (MavlinkUrlError, AffineNHError, OSError) as exc:
        print(f"vehicle_emulator: {exc}", file=sys.stderr, flush=True)
        return 2
    except SystemExit as exc:   # a rejected argument (message in exc.code): bad input
        if isinstance(exc.code, str):
            print(exc.code, file=sys.stderr, flush=True)
            return 2
        raise
    emulator.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
