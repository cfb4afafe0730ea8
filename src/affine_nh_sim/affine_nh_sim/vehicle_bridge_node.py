"""vehicle_bridge: a real (or emulated) vessel over MAVLink, standing where plant_node stands.

Publishes what plant_node publishes in realtime mode, on the same topics, types and QoS:
`state` (ConstrainedState: q, q' from telemetry in the river frame, z' = S1(q)(q' - eta(q)),
z the bridge's own integral, the multiplier as the model's estimate with
multiplier_is_estimate = true, the constraint residual of the measurements), `pose`, `odom`.
Stamps are the vehicle's sample times mapped to this machine's wall clock.
Subscribes `control_input`: tau -> twin-thruster allocation -> thrust curve, limits, rate
limits -> MANUAL_CONTROL (or RC_CHANNELS_OVERRIDE), one command per new state as soon as the
controller answers and at least `mavlink.command_rate_hz`; stale or invalid ControlInput ->
neutral thrust. Also publishes `bridge_status` (BridgeStatus), `vehicle/local_ned`
(nav_msgs/Odometry, the raw telemetry in the autopilot's local NED frame) and `vehicle/command`
(sensor_msgs/Joy, each MAVLink command sent) so that a recording holds the MAVLink streams.
On link loss it stops publishing `state` (the controller's staleness logic acts) and stops
commanding (the vehicle's own failsafe acts). It never arms unless `mavlink.arm` is true. At
run.duration (stop_at_duration) and on SIGINT/SIGTERM/SIGHUP the process deactivates it before it
exits (affine_nh_ros.executor.stop_managed_nodes): neutral thrust, then disarm.
A managed (lifecycle) node: configure opens the link (GCS heartbeat, telemetry read); only while
active does it publish state/pose/odom/vehicle/*, command and arm; deactivate sends neutral thrust
and disarms; bridge_status is published from configure on (docs/interfaces.md, "Lifecycle").
All mathematics lives in affine_nh_core.vessel; the MAVLink logic in mavlink_bridge.py.
See docs/vehicle-bridge.md.
"""
from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path

import numpy as np
from affine_nh_ros.conversions import NS_PER_S, StateMessages, ns_to_stamp, tau_from_msg
from affine_nh_ros.executor import end_when_finalized, run_node
from affine_nh_ros.parameters import ConfigParameters, StartupError, declare_node_parameter
from affine_nh_ros.topics import (BRIDGE_STATUS_TOPIC, COMMAND_TOPIC, CONTROL_INPUT_TOPIC, DATA_QOS, DEFAULT_NAMESPACE,
                                  ODOM_TOPIC, POSE_TOPIC, RAW_TELEMETRY_TOPIC, STATE_TOPIC)
from affine_nh_core import schema
from affine_nh_core.config import build_model
from affine_nh_core.errors import AffineNHError, ConfigError, InvalidInputError
from affine_nh_core.plant import PlantState
from affine_nh_core.vessel import VesselConfig, load_vessel_config
from affine_nh_msgs.msg import BridgeStatus, ConstrainedState, ControlInput
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.task import Future
from sensor_msgs.msg import Joy

from .mavlink_bridge import BridgeSettings, CommandReport, MavlinkVehicleBridge


def default_vehicle_config_path() -> str | None:
    """config/vehicle.yaml of the repository (under $AFFINE_NH_ROOT or above this file), else None."""
    candidates = []
    if os.environ.get("AFFINE_NH_ROOT"):
        candidates.append(Path(os.environ["AFFINE_NH_ROOT"]) / "config" / "vehicle.yaml")
    candidates += [parent / "config" / "vehicle.yaml" for parent in Path(__file__).resolve().parents]
    return next((str(p) for p in candidates if p.is_file()), None)


def _quaternion_from_euler(roll: float, pitch: float, yaw: float, out) -> None:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    out.w = cr * cp * cy + sr * sp * sy
    out.x = sr * cp * cy - cr * sp * sy
    out.y = cr * sp * cy + sr * cp * sy
    out.z = cr * cp * sy - sr * sp * cy


class VehicleBridgeNode(LifecycleNode):
    NODE_NAME = "vehicle_bridge"

    def __init__(self, node_name: str = NODE_NAME, *, namespace: str = DEFAULT_NAMESPACE, **kwargs: object):
        super().__init__(node_name, namespace=namespace, **kwargs)   # kwargs: rclpy Node's (parameter_overrides, ...)
        self.params = ConfigParameters(self)
        config = self.params.config
        self.model = build_model(config)
        self.settings = self._declare_settings()
        self.vessel = self._declare_vessel()
        # default, meaning and range of each: affine_nh_core/parameters.yaml
        frame_id = declare_node_parameter(self, "frame_id")
        child_frame_id = declare_node_parameter(self, "child_frame_id")
        self.status_rate_hz = declare_node_parameter(self, "status_rate_hz")
        self.stop_at_duration = declare_node_parameter(self, "stop_at_duration")
        self.duration = float(config.run.duration)
        self.first_state_wall = None
        self.state_msg_count = 0
        self.exit_code = 0
        self.done = Future()
        try:
            self.bridge = MavlinkVehicleBridge(self.model, config.plant.z0, self.vessel, self.settings, log=self._log)
        except (AffineNHError, ValueError) as exc:
            raise StartupError(str(exc)) from exc
        self.messages = StateMessages(self.model, frame_id, child_frame_id)
        self.lock = threading.Lock()          # the bridge object is shared with the reader thread
        self.active = False                   # lifecycle state active: publish, command, arm
        self.running = False                  # the reader thread runs (configured)
        self.reader = None
        self.entities = []                    # created by on_configure, destroyed by on_cleanup
        self._reset_commands()
        self.raw_msg = Odometry()
        self.raw_msg.header.frame_id = "local_ned"
        self.raw_msg.child_frame_id = "local_ned"   # the twist is expressed in local NED too
        self.command_msg = Joy()
        self.command_msg.header.frame_id = self.settings.command_message
        self.status_msg = BridgeStatus()
        self.get_logger().info("unconfigured: waiting for configure, then activate (scripts/lifecycle.sh "
                               "vehicle_bridge configure; scripts/run_sim.sh drives both)")

    # ---- lifecycle --------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Publishers, the control_input subscription, timers; the reader thread opens the link."""
        lifecycle = self.create_lifecycle_publisher
        self.state_pub = lifecycle(ConstrainedState, STATE_TOPIC, DATA_QOS)
        self.pose_pub = lifecycle(PoseStamped, POSE_TOPIC, DATA_QOS)
        self.odom_pub = lifecycle(Odometry, ODOM_TOPIC, DATA_QOS)
        self.raw_pub = lifecycle(Odometry, RAW_TELEMETRY_TOPIC, DATA_QOS)
        self.command_pub = lifecycle(Joy, COMMAND_TOPIC, DATA_QOS)
        self.status_pub = self.create_publisher(BridgeStatus, BRIDGE_STATUS_TOPIC, DATA_QOS)
        self.entities = [self.state_pub, self.pose_pub, self.odom_pub, self.raw_pub, self.command_pub,
                         self.status_pub,
                         self.create_subscription(ControlInput, CONTROL_INPUT_TOPIC, self.on_control_input, DATA_QOS),
                         self.create_timer(1.0 / self.settings.command_rate_hz, self.on_command_timer),
                         self.create_timer(1.0, self.on_heartbeat_timer)]
        self.running = True
        self.reader = threading.Thread(target=self.read_loop, name="mavlink_reader", daemon=True)
        self.reader.start()
        self._log_configuration()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Neutral until the first ControlInput after activation (no tau from before it is used)."""
        self._reset_commands()
        self.active = True
        self.get_logger().info("active: publishing state, commanding the vehicle")
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_vehicle("deactivated")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.active:
            self._stop_vehicle("shutting down")
        self._release()
        end_when_finalized(self)
        return TransitionCallbackReturn.SUCCESS

    def _reset_commands(self) -> None:
        self.tau = None                       # last valid tau, None after an invalid one
        self.tau_received = -math.inf         # time.monotonic() of the last ControlInput
        self.tau_state_stamp = -1             # state_stamp (ns) of the last ControlInput
        self.commanded_state_stamp = -1       # state_stamp of the tau last sent
        self.invalid_detail = ""
        self.last_sent = -math.inf            # time.monotonic() of the last command period
        self.last_event_sent = -math.inf      # time.monotonic() of the last command sent for a new state
        self.last_report: CommandReport | None = None
        self.last_status = -math.inf

    def _stop_vehicle(self, why: str) -> None:
        """One neutral command (published on vehicle/command), then disarm; no command after it."""
        self.tau, self.invalid_detail = None, why
        self.command_period()
        self.active = False
        with self.lock:
            sent = self.bridge.disarm()
        self.get_logger().info(f"{why}: neutral thrust sent, {'disarm sent' if sent else 'no link to disarm on'}; "
                               "no state published, no commands sent until activated")

    def _release(self) -> None:
        """Stop the reader, close the link, destroy what on_configure created."""
        self.running = False
        if self.reader is not None and self.reader.is_alive():
            self.reader.join(timeout=1.0)
        self.reader = None
        with self.lock:
            self.bridge.close()
        for entity in self.entities:
            if entity in self._managed_entities:
                self.destroy_lifecycle_publisher(entity)
            elif entity in self.publishers:
                self.destroy_publisher(entity)
            elif entity in self.subscriptions:
                self.destroy_subscription(entity)
            else:
                self.destroy_timer(entity)
        self.entities = []

    def _log_configuration(self) -> None:
        self.get_logger().info(
            f"MAVLink vehicle bridge for {self.model.describe()} on {self.settings.url}: "
            f"{self.settings.command_message} at >= {self.settings.command_rate_hz:g} Hz, telemetry "
            f"{self.settings.telemetry_source}, arm={'YES' if self.settings.arm else 'never'}, river frame "
            f"origin ({self.vessel.origin_north}, {self.vessel.origin_east}) m NED, downstream "
            f"{self.vessel.downstream_bearing_deg} deg, +x to {self.vessel.across}; thrusters "
            f"+-{self.vessel.half_beam} m, {self.vessel.thrust_curve}, {self.vessel.max_forward_thrust}/"
            f"-{self.vessel.max_reverse_thrust} N, {self.vessel.thrust_rate_limit} N/s")

    # ---- parameters -------------------------------------------------------------------------
    def _declare_settings(self) -> BridgeSettings:
        # default, meaning, range and choices of each mavlink.* parameter: affine_nh_core/parameters.yaml
        values = {key.split(".", 1)[1]: declare_node_parameter(self, key) for key in schema.section_entries("mavlink")}
        try:
            return BridgeSettings(**values).validate()
        except ValueError as exc:
            raise StartupError(str(exc)) from exc

    def _declare_vessel(self) -> VesselConfig:
        path = declare_node_parameter(self, "vehicle_config")
        try:
            base = load_vessel_config(path or default_vehicle_config_path())
        except ConfigError as exc:
            raise StartupError(f"parameter vehicle_config: {exc}") from exc
        # the defaults are the vehicle_config file's; meaning and range: affine_nh_core/parameters.yaml
        values = {key: declare_node_parameter(self, key, default) for key, default in base.to_flat_dict().items()}
        try:
            return VesselConfig.from_flat_dict(values)
        except ConfigError as exc:
            raise StartupError(f"parameter {exc}") from exc

    def _log(self, level: str, text: str) -> None:
        # rclpy wants one severity per call site, hence three calls
        if level == "error":
            self.get_logger().error(text)
        elif level == "warn":
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)

    # ---- telemetry (reader thread) ------------------------------------------------------------
    def read_loop(self) -> None:
        while self.running:
            try:
                with self.lock:
                    connected = self.bridge.connect(time.time())
                if not connected:
                    time.sleep(0.1)
                    continue
                message = self.bridge.receive(timeout=0.05)
                if message is None:
                    continue
                with self.lock:
                    sample = self.bridge.handle_message(message, time.time())
                    raw = self.bridge.last_raw
                if raw is not None:
                    self.publish_raw(raw)
                if sample is not None:
                    self.publish_sample(sample)
            except Exception as exc:  # noqa: BLE001 - the reader must survive anything the link sends
                if not self.running or not self.context.ok():
                    return                  # shutting down
                self._log("error", f"MAVLink reader: {type(exc).__name__}: {exc}; continuing")
                time.sleep(0.05)

    def publish_sample(self, sample) -> None:
        if not self.active:
            return                          # inactive: telemetry is read (link monitor), not published
        stamp_ns = int(round(sample.stamp * NS_PER_S))
        state = PlantState(sample.stamp, sample.q, sample.q_dot, sample.z, sample.z_dot, sample.multiplier,
                           sample.constraint_residual)
        self.state_pub.publish(self.messages.fill_state(state, stamp_ns, multiplier_is_estimate=True))
        self.pose_pub.publish(self.messages.fill_pose(sample.q, stamp_ns))
        self.odom_pub.publish(self.messages.fill_odometry(sample.q, sample.q_dot, stamp_ns))
        self.state_msg_count += 1
        if self.first_state_wall is None:
            self.first_state_wall = time.monotonic()
            self.get_logger().info(f"first state published: t = 0 of the run (stamp {sample.stamp:.3f})")

    def publish_raw(self, raw) -> None:
        if not self.active:
            return
        stamp, vehicle = raw
        msg = self.raw_msg
        ns_to_stamp(int(round(stamp * NS_PER_S)), msg.header.stamp)
        pose = msg.pose.pose
        pose.position.x, pose.position.y, pose.position.z = float(vehicle.north), float(vehicle.east), float(vehicle.down)
        _quaternion_from_euler(vehicle.roll, vehicle.pitch, vehicle.yaw, pose.orientation)
        twist = msg.twist.twist
        twist.linear.x, twist.linear.y, twist.linear.z = float(vehicle.v_north), float(vehicle.v_east), float(vehicle.v_down)
        twist.angular.z = float(vehicle.yaw_rate)
        self.raw_pub.publish(msg)

    # ---- commands -----------------------------------------------------------------------------
    def on_control_input(self, msg: ControlInput) -> None:
        if not self.active:
            return                          # inactive: no command leaves the bridge
        try:
            state_stamp_ns, tau = tau_from_msg(msg, self.model.r)
        except InvalidInputError as exc:
            self.tau = None
            self.invalid_detail = f"invalid ControlInput: {exc}"
            with self.lock:
                self.bridge.counters.rejected_commands += 1
            self.get_logger().warning(f"{self.invalid_detail}; neutral thrust", throttle_duration_sec=1.0)
            self.command_period()
            return
        self.tau = tau
        self.invalid_detail = ""
        self.tau_received = time.monotonic()
        self.tau_state_stamp = state_stamp_ns
        # one command per new state, as soon as the controller has answered it (capped at 4x the rate)
        if state_stamp_ns != self.commanded_state_stamp and \
                time.monotonic() - self.last_event_sent >= 0.25 / self.settings.command_rate_hz:
            self.last_event_sent = time.monotonic()
            self.command_period()

    def on_command_timer(self) -> None:
        # keep-alive: only when no command went out for 1.5 periods (new states drive the commands)
        if not self.active:
            if time.monotonic() - self.last_status >= 1.0 / self.status_rate_hz:
                self.publish_status(None)
        elif time.monotonic() - self.last_sent >= 1.5 / self.settings.command_rate_hz:
            self.command_period()
        elif time.monotonic() - self.last_status >= 1.0 / self.status_rate_hz:
            self.publish_status(self.last_report)

    def command_period(self) -> None:
        now_mono = time.monotonic()
        tau, reason = self.tau, ""
        if tau is None:
            reason = self.invalid_detail or "no ControlInput received yet"
        elif now_mono - self.tau_received > self.settings.command_timeout:
            reason = (f"ControlInput is {now_mono - self.tau_received:.3f} s old "
                      f"(mavlink.command_timeout {self.settings.command_timeout} s)")
            tau = None
        with self.lock:
            report = self.bridge.command(time.time(), tau, reason)
        self.last_sent = now_mono
        if tau is not None:
            self.commanded_state_stamp = self.tau_state_stamp
        if report.sent:
            msg = self.command_msg
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.axes = [report.x / 1000.0, report.r / 1000.0]
            msg.buttons = list(report.pwm) if report.pwm else [report.x, report.r]
            self.command_pub.publish(msg)
        self.last_report = report
        self.publish_status(report)

    def on_heartbeat_timer(self) -> None:
        with self.lock:
            self.bridge.send_heartbeat(time.time(), may_arm=self.active)
        if self.first_state_wall is not None:
            elapsed = time.monotonic() - self.first_state_wall
            with self.lock:
                counters = self.bridge.counters
                self.get_logger().info(
                    f"t = {elapsed:.0f} s  link {'up' if self.bridge.monitor.up else 'DOWN'}  states "
                    f"{self.state_msg_count}  commands {counters.commands_sent}  saturated periods "
                    f"{counters.saturation_count}  rejected {counters.rejected_messages}")
            if self.stop_at_duration and elapsed >= self.duration and not self.done.done():
                self.get_logger().info(f"run complete: {self.duration:g} s since the first state; "
                                       "stopping (deactivate: neutral thrust, disarm)")
                self.done.set_result(True)

    def publish_status(self, report: CommandReport | None) -> None:
        now = time.time()
        msg = self.status_msg
        msg.header.stamp = self.get_clock().now().to_msg()
        with self.lock:
            bridge = self.bridge
            msg.link_up = bridge.link_up(now)
            age = bridge.monitor.telemetry_age(now)
            msg.telemetry_age = float(age) if math.isfinite(age) else -1.0
            msg.armed = bool(bridge.armed)
            counters = bridge.counters
            msg.saturation_count = int(counters.saturation_count)
            msg.rejected_messages = int(counters.rejected_messages + counters.rejected_commands)
            if report is not None:
                msg.thrust_requested = [float(v) for v in report.thrust_requested]
                msg.thrust_commanded = [float(v) for v in report.thrust_commanded]
                msg.saturated = bool(report.saturated or report.rate_limited)
            parts = [] if self.active else ["inactive: no state published, no commands sent (lifecycle)"]
            if bridge.connect_error:
                parts.append(bridge.connect_error)
            elif not msg.link_up:
                parts.append("link down: " + bridge.monitor.reason(now) + "; no state published, no commands sent")
            if report is not None and report.reason and msg.link_up:
                parts.append("neutral thrust: " + report.reason)
            if report is not None and report.saturated:
                parts.append("thrust limit active")
            if report is not None and report.rate_limited:
                parts.append("thrust rate limit active")
            if counters.last_problem:
                parts.append("last rejected: " + counters.last_problem)
            msg.detail = "; ".join(parts) if parts else "ok"
        self.status_pub.publish(msg)
        self.last_status = time.monotonic()

    def destroy_node(self):
        self.running = False
        if self.reader is not None and self.reader.is_alive():
            self.reader.join(timeout=1.0)
        with self.lock:
            self.bridge.close()
        return super().destroy_node()


def main(args=None) -> int:
    # The MAVLink reader thread publishes; with rclpy's experimental EventsExecutor the node's
    # timers then stopped firing (seen with rclpy 7.1.6), the SingleThreadedExecutor is fine.
    os.environ["AFFINE_NH_EXECUTOR"] = "single"
    return run_node(VehicleBridgeNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
