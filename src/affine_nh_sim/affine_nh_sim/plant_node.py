"""plant_node: the simulated system, affine_nh_core's exact ConstrainedPlant behind ROS topics.

Subscribes `control_input` (affine_nh_msgs/ControlInput), holds tau (zero-order hold) and
publishes `state` (affine_nh_msgs/ConstrainedState, with the multiplier and the constraint
residual), `pose` (geometry_msgs/PoseStamped) and `odom` (nav_msgs/Odometry).

mode:=lockstep (default)  simulated time: publishes /clock and the state at t_k, waits for the
    ControlInput whose state_stamp is t_k, advances one control period and publishes t_{k+1};
    exits 0 after the last period of run.duration. Deterministic: the tau sequence equals
    affine_nh_core.closed_loop.run_closed_loop for the same configuration.
mode:=realtime  wall clock: integrates at plant_rate_hz on a timer, publishes the state at
    state_rate_hz, applies zero tau when no command came for command_timeout s.
See docs/interfaces.md for the protocol.
"""
from __future__ import annotations

import time

import numpy as np
from affine_nh_ros.conversions import StateMessages, ns_to_stamp, step_time_ns, tau_from_msg
from affine_nh_ros.executor import run_node
from affine_nh_ros.pacer import make_plant_pacer
from affine_nh_ros.parameters import ConfigParameters, StartupError, declare_node_parameter
from affine_nh_ros.scheduling import apply_scheduling
from affine_nh_ros.topics import (CLOCK_TOPIC, CONTROL_INPUT_TOPIC, CONTROLLER_STATUS_TOPIC, DEFAULT_NAMESPACE,
                                  MODES, ODOM_TOPIC, POSE_TOPIC, REFERENCE_TOPIC, STATE_TOPIC, input_qos, output_qos)
from affine_nh_core.config import build_model, build_plant
from affine_nh_core.plant import PlantState
from affine_nh_core.real_loop import build_actuation, build_noise
from affine_nh_core.errors import AffineNHError, InvalidInputError, SimulationDivergedError
from affine_nh_msgs.msg import ConstrainedState, ControlInput, ControllerStatus
from geometry_msgs.msg import PoseStamped
from lifecycle_msgs.msg import State, TransitionEvent
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock


CONTROLLER_NODE = "controller_node"


class PlantNode(Node):
    NODE_NAME = "plant_node"
    LATENCY_SAMPLES = 100_000
    MAX_CATCH_UP = 20        # realtime: at most this many plant periods integrated in one late tick
    TRAJECTORY_WAIT_S = 10.0  # realtime, wait_for_trajectory: s waited for trajectory_node once the rest matched

    def __init__(self, node_name: str = NODE_NAME, *, namespace: str = DEFAULT_NAMESPACE, **kwargs: object):
        super().__init__(node_name, namespace=namespace, **kwargs)   # kwargs: rclpy Node's (parameter_overrides, ...)
        self.params = ConfigParameters(self)
        config = self.params.config
        flat = config.to_flat_dict()
        self.control_rate_hz = float(flat["run.control_rate_hz"])
        self.samples = config.samples                         # K = round(duration * rate)
        # default, meaning, range or choices of each: affine_nh_core/parameters.yaml
        self.mode = declare_node_parameter(self, "mode", choices=MODES)
        apply_scheduling(self)
        self.plant_rate_hz = declare_node_parameter(self, "plant_rate_hz", self.control_rate_hz)
        self.state_rate_hz = declare_node_parameter(self, "state_rate_hz", self.plant_rate_hz)
        self.pose_rate_hz = declare_node_parameter(self, "pose_rate_hz")
        self.command_timeout = declare_node_parameter(self, "command_timeout")
        self.retry_period = declare_node_parameter(self, "lockstep_retry_period")
        self.answer_timeout = declare_node_parameter(self, "lockstep_answer_timeout")
        self.stop_at_duration = declare_node_parameter(self, "stop_at_duration")
        self.wait_for_recorder = declare_node_parameter(self, "wait_for_recorder")
        self.wait_for_trajectory = declare_node_parameter(self, "wait_for_trajectory")
        frame_id = declare_node_parameter(self, "frame_id")
        child_frame_id = declare_node_parameter(self, "child_frame_id")

        self.Ts = 1.0 / self.control_rate_hz
        plant_period = 1.0 / (self.plant_rate_hz if self.mode == "realtime" else self.control_rate_hz)
        self.publish_every = self._ratio(self.plant_rate_hz, self.state_rate_hz, "state_rate_hz") \
            if self.mode == "realtime" else 1
        sample_rate = self.plant_rate_hz if self.mode == "realtime" else self.control_rate_hz
        self.pose_every = 0 if self.pose_rate_hz == 0.0 else max(1, int(round(sample_rate / self.pose_rate_hz)))
        self.plant_period = plant_period
        self.step_rate_hz = 1.0 / plant_period
        self.total_steps = int(round(float(flat["run.duration"]) * self.step_rate_hz))

        self.model = build_model(config)
        try:
            self.plant = build_plant(config, self.model)
        except AffineNHError as exc:
            raise StartupError(str(exc)) from exc
        try:   # the real loop of affine_nh_core.real_loop: delay, vehicle limit and lag; measurement noise
            actuation = build_actuation(config, self.model.r, period=self.Ts if self.mode == "lockstep" else plant_period)
            noise = build_noise(config, self.model, period=plant_period * self.publish_every)
        except AffineNHError as exc:
            raise StartupError(f"parameter {exc}") from exc
        self.actuation = None if actuation.identity else actuation
        self.noise = None if noise.identity else noise
        self.measured = None             # (k, PlantState) published for step k (a re-publication repeats it)
        self.messages = StateMessages(self.model, frame_id, child_frame_id)
        self.clock_msg = Clock()
        self.tau = np.zeros(self.model.r)
        self.k = 0                       # steps done; the current state is at t_k = k * plant_period
        self.last_pose_k = None
        self.exit_code = 0
        self.done = Future()

        self.state_pub = self.create_publisher(ConstrainedState, STATE_TOPIC, output_qos(self.mode))
        self.pose_pub = self.create_publisher(PoseStamped, POSE_TOPIC, output_qos(self.mode))
        self.odom_pub = self.create_publisher(Odometry, ODOM_TOPIC, output_qos(self.mode))
        self.clock_pub = (self.create_publisher(Clock, CLOCK_TOPIC, output_qos(self.mode))
                          if self.mode == "lockstep" else None)
        self.create_subscription(ControlInput, CONTROL_INPUT_TOPIC, self.on_control_input, input_qos(self.mode))
        # the controller's lifecycle (rcl publishes each transition): a cause named at once, not after a timeout
        self.controller_inactive_since = None
        self.status_sub = None           # lockstep, while no answer comes: the controller's status says why
        self.controller_waiting = ""
        self.create_subscription(TransitionEvent, f"{CONTROLLER_NODE}/transition_event", self.on_controller_transition, 10)

        self.t0_ns = 0                   # stamp of t = 0 (0 in lockstep, wall time in realtime)
        self.last_publish_wall = 0.0
        self.last_answer_wall = 0.0      # lockstep: when a command last advanced the plant (begin, step)
        self.last_command_wall = None
        self.command_timed_out = False
        self.rejected = 0
        # realtime: receipt of a command minus its state's stamp; a uniform sample of at most LATENCY_SAMPLES
        # (Algorithm R) so that a long run does not grow the node's memory; count and max are exact
        self.latencies_ns = np.empty(self.LATENCY_SAMPLES, dtype=np.int64)
        self.latency_count, self.latency_max_ns = 0, 0
        self.latency_rng = np.random.default_rng(0)
        self.wall_start = None
        self.next_progress = 1.0
        # when the plant steps (lockstep on each command, realtime at a fixed rate): affine_nh_ros.pacer
        self.pacer = make_plant_pacer(self, self.mode, plant_period, self.retry_period, self.MAX_CATCH_UP)
        self.startup_timer = self.create_timer(0.02, self.check_startup)
        self.waiting_since = time.monotonic()
        self.others_ready_since = None   # wait_for_trajectory: when all but trajectory_node had matched
        self.get_logger().info(
            f"{self.model.describe()} mode={self.mode} duration={flat['run.duration']} s "
            f"rate={self.control_rate_hz:g} Hz integrator_dt={flat['run.integrator_dt']} s "
            f"config={self.params.config_path or 'built-in defaults'}; waiting for controller_node")

    @staticmethod
    def _ratio(rate: float, sub_rate: float, name: str) -> int:
        ratio = rate / sub_rate
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise StartupError(f"parameter {name}: {sub_rate} Hz must divide plant_rate_hz = {rate} Hz")
        return int(round(ratio))

    # ---- start-up ---------------------------------------------------------------------------
    def check_startup(self) -> None:
        """Start once a controller subscribes to the state and publishes control_input (discovery done); with
        wait_for_trajectory (realtime) once trajectory_node's subscription to state matched too, or
        TRAJECTORY_WAIT_S after the rest, saying so."""
        if not self._readers_ready(trajectory=False):
            if time.monotonic() - self.waiting_since > 10.0:
                self.get_logger().warning("still waiting for the controller (a subscriber on state and a publisher "
                                          "on control_input) and, in lockstep, for a publisher on reference",
                                          throttle_duration_sec=10.0)
            return
        if self.mode == "realtime" and self.wait_for_trajectory and not self._readers_ready(trajectory=True):
            self.others_ready_since = self.others_ready_since or time.monotonic()
            if time.monotonic() - self.others_ready_since < self.TRAJECTORY_WAIT_S:
                return
            self.get_logger().warning(
                f"trajectory_node has not matched state (or published reference) {self.TRAJECTORY_WAIT_S:g} s after "
                "the controller did: starting without it; its reference starts at the first state it receives, so "
                "the run has no reference until then (see trajectory_node's log)")
        self.startup_timer.cancel()
        self.destroy_timer(self.startup_timer)
        self.wall_start = time.monotonic()
        self.pacer.start()
        zero = f"; t = 0 at stamp {self.t0_ns} ns" if self.mode == "realtime" else ""   # trajectory_node's t0 too
        self.get_logger().info(f"controller found: running ({self.mode}){zero}")

    def _readers_ready(self, trajectory: bool) -> bool:
        """The readers the plant waits for have matched: the controller (and, with `trajectory`, trajectory_node's
        subscription to state and its reference publisher); in lockstep a reference publisher; the recorder."""
        state_readers = 2 if trajectory else 1
        states = self.state_pub.get_subscription_count()
        ready = states >= state_readers and self.count_publishers(self.resolve_topic_name(CONTROL_INPUT_TOPIC)) >= 1
        if self.mode == "lockstep" or trajectory:   # the trajectory node (lockstep: it answers /clock)
            ready = ready and self.count_publishers(self.resolve_topic_name(REFERENCE_TOPIC)) >= 1
        if self.wait_for_recorder:    # one more subscriber (the recorder) on every topic the plant publishes
            ready = (ready and states >= state_readers + 1
                     and self.pose_pub.get_subscription_count() >= 1
                     and self.odom_pub.get_subscription_count() >= 1
                     and (self.clock_pub is None or self.clock_pub.get_subscription_count() >= 2))
        return ready

    def begin(self, t0_ns: int) -> None:
        """The pacer started: t = 0 is t0_ns; publish the first state."""
        self.t0_ns = t0_ns
        self.last_command_wall = self.last_answer_wall = time.monotonic()
        self.publish_state()

    # ---- publishing -------------------------------------------------------------------------
    def stamp_ns(self) -> int:
        return self.t0_ns + step_time_ns(self.k, self.step_rate_hz)

    def measured_state(self) -> PlantState:
        """The plant's state, or with run.measurement_noise what a sensor reports of it (once per step)."""
        state = self.plant.state
        if self.noise is None:
            return state
        if self.measured is None or self.measured[0] != self.k:
            q, q_dot, z, z_dot = self.noise.measure(state.q.tolist(), state.q_dot.tolist())
            self.measured = (self.k, PlantState(state.t, np.array(q), np.array(q_dot), np.array(z), np.array(z_dot),
                                                state.multiplier, state.constraint_residual))
        return self.measured[1]

    def publish_state(self) -> None:
        state = self.measured_state()
        stamp = self.stamp_ns()
        # the state first: it is what the controller waits for (the trajectory node already sent the
        # reference for this t_k when it saw the previous /clock)
        self.state_pub.publish(self.messages.fill_state(state, stamp))
        if self.clock_pub is not None:
            ns_to_stamp(stamp, self.clock_msg.clock)
            self.clock_pub.publish(self.clock_msg)
        self.last_publish_wall = time.monotonic()
        if self.pose_every and (self.last_pose_k is None or self.k - self.last_pose_k >= self.pose_every):
            self.last_pose_k = self.k
            self.pose_pub.publish(self.messages.fill_pose(state.q, stamp))
            self.odom_pub.publish(self.messages.fill_odometry(state.q, state.q_dot, stamp))

    def log_progress(self) -> None:
        t = self.k * self.plant_period
        if t + 1e-12 >= self.next_progress:
            wall = time.monotonic() - self.wall_start
            self.get_logger().info(f"t = {t:.3f} s of {self.total_steps * self.plant_period:g} s "
                                   f"({t / wall if wall > 0 else 0.0:.2f} simulated s per wall s)")
            self.next_progress = (int(t) + 1) if t < 10 else (int(t / 5) + 1) * 5.0

    # ---- the controller's lifecycle ----------------------------------------------------------
    def on_controller_transition(self, msg: TransitionEvent) -> None:
        """Say at once that the controller was deactivated, re-activated or finalized during the run."""
        if self.wall_start is None:      # before the run: run_sim.sh's configure and activate
            return
        goal, t = msg.goal_state.id, self.k * self.plant_period
        if goal == State.PRIMARY_STATE_INACTIVE and msg.start_state.id == State.TRANSITION_STATE_DEACTIVATING:
            self.controller_inactive_since = t
            self.get_logger().warning(
                f"{CONTROLLER_NODE} is inactive (deactivated during the run at t = {t:.3f} s); "
                + (f"waiting for activate up to lockstep_answer_timeout ({self.answer_timeout:g} s)"
                   if self.mode == "lockstep" else f"zero tau after command_timeout ({self.command_timeout:g} s)")
                + f" (scripts/lifecycle.sh {CONTROLLER_NODE} activate)")
        elif goal == State.PRIMARY_STATE_ACTIVE and self.controller_inactive_since is not None:
            self.controller_inactive_since = None
            self.get_logger().info(f"{CONTROLLER_NODE} is active again at t = {t:.3f} s (its integrators restart "
                                   "from t = 0 of eq. (19))")
        elif goal == State.PRIMARY_STATE_FINALIZED:
            self.get_logger().error(f"{CONTROLLER_NODE} was shut down through its lifecycle (finalized) at t = "
                                    f"{t:.3f} s: it can never command again")

    # ---- commands ---------------------------------------------------------------------------
    def on_control_input(self, msg: ControlInput) -> None:
        try:
            state_stamp_ns, tau = tau_from_msg(msg, self.model.r)
        except InvalidInputError as exc:
            self.rejected += 1
            self.get_logger().warning(f"control_input rejected ({exc}); holding the previous tau",
                                      throttle_duration_sec=1.0)
            return
        self.pacer.on_command(state_stamp_ns, tau)

    def hold(self, state_stamp_ns: int, tau: np.ndarray) -> None:
        """Realtime: hold tau for the coming plant periods (zero-order hold) and record its latency."""
        self.tau = tau
        self.last_command_wall = time.monotonic()
        self.record_latency(time.time_ns() - state_stamp_ns)
        if self.command_timed_out:
            self.command_timed_out = False
            self.get_logger().info("control_input resumed")

    def step(self, tau: np.ndarray) -> None:
        """Lockstep: advance one control period with tau held, then publish t_{k+1} (or finish)."""
        if self.k + 1 >= self.total_steps and self.stop_at_duration:
            self.k += 1
            self.finish()
            return
        if not self.advance(tau, self.Ts):
            return
        self.k += 1
        self.last_answer_wall = time.monotonic()
        if self.status_sub is not None:  # answered again: the stall is over
            self.destroy_subscription(self.status_sub)
            self.status_sub, self.controller_waiting = None, ""
        self.publish_state()
        self.log_progress()

    def advance(self, tau: np.ndarray, duration: float) -> bool:
        """The core's plant over `duration` with tau held; a divergence ends the node (exit 1) and gives False."""
        try:
            if self.actuation is None:
                self.plant.advance(tau, duration)
            else:                        # duration is the period the actuation was built for
                for tau_applied, steps in self.actuation.schedule([float(v) for v in tau]):
                    self.plant.advance(tau_applied, steps * self.actuation.h)
        except SimulationDivergedError as exc:
            self.get_logger().error(f"simulation diverged: {exc}")
            self.exit_code = 1
            self.done.set_result(True)
            return False
        return True

    def republish(self) -> None:
        """Lockstep: re-publish the current state when nobody answered (a message lost at start-up);
        after lockstep_answer_timeout without an answer the controller is gone or hung: end the run."""
        waited = time.monotonic() - self.last_answer_wall
        if self.status_sub is None:      # only while stalled: no cost per period
            self.status_sub = self.create_subscription(ControllerStatus, CONTROLLER_STATUS_TOPIC,
                                                       self.on_controller_status, input_qos(self.mode))
        if self.answer_timeout > 0 and waited > self.answer_timeout:
            why = ("is not responding (stopped, hung, or left inactive: scripts/lifecycle.sh controller_node get)"
                   if self.controller_inactive_since is None else
                   f"was left inactive (deactivated at t = {self.controller_inactive_since:.3f} s, never activated again)")
            if self.controller_waiting and self.controller_inactive_since is None:
                why = (f"waits for its reference: no reference from trajectory_node for t = {self.k * self.Ts:.6f} s "
                       "(trajectory_node stopped or hung? see its log)")
            self.get_logger().error(f"no control_input answered the state at t = {self.k * self.Ts:.6f} s for "
                                    f"{waited:.1f} s (lockstep_answer_timeout {self.answer_timeout:g} s): the "
                                    f"controller ({CONTROLLER_NODE}) {why}; stopping the run")
            self.exit_code = 1
            self.done.set_result(True)
            return
        self.get_logger().warning(f"no control_input for t = {self.k * self.Ts:.6f} s after "
                                  f"{self.retry_period:g} s; re-publishing /clock and the state",
                                  throttle_duration_sec=5.0)
        self.publish_state()

    def on_own_pause(self, seconds: float) -> None:
        """Lockstep: this process did not run for `seconds` (stopped or starved); the controller's answer is
        awaited that much longer, as simulated time did not advance either."""
        self.last_answer_wall += seconds
        self.get_logger().warning(f"plant_node did not run for {seconds:.1f} s (its process stopped or starved); "
                                  "that time is not counted against the controller's answer")

    def on_controller_status(self, msg: ControllerStatus) -> None:
        """Lockstep, stalled: the controller's own word on why it does not answer (it lacks the reference)."""
        if msg.status == ControllerStatus.STATUS_WAITING and msg.detail.startswith("no reference"):
            self.controller_waiting = msg.detail

    # ---- realtime ---------------------------------------------------------------------------
    def advance_periods(self, steps: int, t0_ns: int) -> None:
        """Realtime: integrate `steps` plant periods with tau held (zero after command_timeout), t = 0 at t0_ns."""
        self.t0_ns = t0_ns
        if self.last_command_wall is not None and time.monotonic() - self.last_command_wall > self.command_timeout:
            if not self.command_timed_out:
                self.command_timed_out = True
                self.get_logger().warning(f"no control_input for {self.command_timeout:g} s: applying zero tau")
            self.tau = np.zeros(self.model.r)
        publish = False
        for _ in range(steps):
            if not self.advance(self.tau, self.plant_period):
                return
            self.k += 1
            publish = publish or self.k % self.publish_every == 0
            if self.stop_at_duration and self.k >= self.total_steps:
                self.publish_state()
                self.finish()
                return
        if publish:
            self.publish_state()
            self.log_progress()

    # ---- end --------------------------------------------------------------------------------
    def finish(self) -> None:
        wall = time.monotonic() - self.wall_start
        t = self.k * self.plant_period
        self.get_logger().info(f"run complete: {t:.3f} s simulated in {wall:.2f} s wall "
                               f"({t / wall if wall > 0 else 0.0:.2f} simulated s per wall s), "
                               f"{self.rejected} command(s) rejected")
        if self.latency_count:
            lat = self.latencies_ns[:min(self.latency_count, self.LATENCY_SAMPLES)] * 1e-6
            self.get_logger().info(
                f"state-to-command latency (command receipt minus the stamp of the state it answers, "
                + (f"percentiles over a uniform sample of {lat.size}, " if lat.size < self.latency_count else "")
                + f"{self.latency_count} commands): p50 {np.percentile(lat, 50):.3f} ms, p99 {np.percentile(lat, 99):.3f} ms, "
                f"max {self.latency_max_ns * 1e-6:.3f} ms")
        self.exit_code = 0
        if not self.done.done():
            self.done.set_result(True)


    def record_latency(self, latency_ns: int) -> None:
        """Keep a uniform sample of the latencies (Algorithm R) and their exact maximum."""
        i = self.latency_count
        if i < self.LATENCY_SAMPLES:
            self.latencies_ns[i] = latency_ns
        else:
            j = int(self.latency_rng.integers(0, i + 1))
            if j < self.LATENCY_SAMPLES:
                self.latencies_ns[j] = latency_ns
        self.latency_count = i + 1
        self.latency_max_ns = max(self.latency_max_ns, latency_ns)


def main(args=None) -> int:
    return run_node(PlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
