"""controller_node: affine_nh_core's AdaptiveController (paper eq. 15, 19, 20) behind ROS topics.

Subscribes `state` (ConstrainedState) and `reference` (Reference); publishes `control_input`
(ControlInput, with the stamp of the state it used) and `controller_status` (ControllerStatus:
every signal the paper plots, tau, compute time, ages, status).

mode:=lockstep (default)  computes exactly once per state stamp t_k, when it holds the state and
    the reference stamped t_k; a re-published state gets the same answer again.
mode:=realtime  a wall-clock timer at run.control_rate_hz sets the periods; a state (reference)
    older than state_timeout (reference_timeout) gives tau = 0 and the stale status, and control
    resumes when fresh data returns. When a period's command is computed is `trigger`:
    timer (default)  at the timer tick, with the latest state.
    arrival  once per timer period: as soon as a new state arrives in it, or at the timer tick
        (its deadline, with the latest state) when none did. Lower latency (one delivery after
        the sample instead of timer_phase periods), but the command instants then jitter with
        the deliveries (docs/interfaces.md has the measured trade-off).
    state  once per new state, whatever the timer: for a vehicle whose telemetry sets the pace
        (set run.control_rate_hz to its rate: the integrals of eq. 19 and Remark 4 use that
        period); the timer then only watches for stale input.
Rejected input (NaN, inf, wrong length) is reported with a throttled warning naming the field;
the last good input is kept and no non-finite tau is ever published. `~/reset` (std_srvs/Trigger)
re-initialises the integrators. Gains are parameters (`controller.*`) changeable at run time:
a change is validated by the core and rejected with its reason, or applied between two periods.
A managed (lifecycle) node: configure creates its topics and ~/reset, activate resets the
integrators (t = 0 of eq. (19)) and starts the pacer; only an active controller publishes;
deactivate stops the pacer and, in realtime mode, sends one tau = 0; shutdown (finalized) ends the process
with status 1 (docs/interfaces.md, "Lifecycle").
"""
from __future__ import annotations

import time

import numpy as np
from affine_nh_core.config import build_controller, build_gains, build_nominal_model, build_robust_options
from affine_nh_core.errors import AffineNHError, ConfigError, InvalidInputError, SingularInputMatrixError
from affine_nh_msgs.msg import ConstrainedState, ControlInput, ControllerStatus, Reference
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from rclpy.task import Future
from std_srvs.srv import Trigger

from affine_nh_ros.conversions import (NS_PER_S, fill_control_input_msg, ns_to_stamp, reference_from_msg,
                                       state_from_msg, to_msg_array)
from affine_nh_ros.executor import end_when_finalized, run_node
from affine_nh_ros.pacer import make_controller_pacer
from affine_nh_ros.parameters import ConfigParameters, declare_node_parameter
from affine_nh_ros.scheduling import apply_scheduling
from affine_nh_ros.topics import (CONTROLLER_STATUS_TOPIC, CONTROL_INPUT_TOPIC, DEFAULT_NAMESPACE, MODES,
                                  REFERENCE_TOPIC, STATE_TOPIC, input_qos, output_qos)

#: the parameters that may change while running (everything else is read-only after start-up)
GAIN_KEYS = ("controller.alpha1", "controller.alpha2", "controller.ks", "controller.k_lambda",
             "controller.gamma", "controller.theta_hat0")
# robust options that may change at run time (controller.tau_limit is fixed for a run: it is the vehicle's)
OPTION_KEYS = ("controller.boundary_layer", "controller.adaptation_dead_zone", "controller.theta_hat_max",
               "controller.leakage")

_EMPTY = to_msg_array(())


class ControllerNode(LifecycleNode):
    NODE_NAME = "controller_node"
    MAX_REFERENCES = 256      # lockstep: references held by stamp (trajectory_node sends 64 ahead)

    def __init__(self, node_name: str = NODE_NAME, *, namespace: str = DEFAULT_NAMESPACE, **kwargs: object):
        super().__init__(node_name, namespace=namespace, **kwargs)   # kwargs: rclpy Node's (parameter_overrides, ...)
        self.params = ConfigParameters(self, writable=GAIN_KEYS + OPTION_KEYS)
        config = self.params.config
        # default, meaning, range or choices of each: affine_nh_core/parameters.yaml
        self.mode = declare_node_parameter(self, "mode", choices=MODES)
        apply_scheduling(self)
        self.state_timeout = declare_node_parameter(self, "state_timeout")
        self.reference_timeout = declare_node_parameter(self, "reference_timeout")
        self.trigger = declare_node_parameter(self, "trigger")
        self.timer_phase = declare_node_parameter(self, "timer_phase")
        self.log_period = declare_node_parameter(self, "log_period")

        self.model = build_nominal_model(config)
        self.controller = build_controller(config, self.model)
        self.control_rate_hz = float(config.run.control_rate_hz)
        self.r = self.model.r

        self.add_on_set_parameters_callback(self.validate_parameters)
        self.add_post_set_parameters_callback(self.apply_parameters)

        self.state = None                 # last good PlantState
        self.state_ns = None
        self.reference = None             # realtime: last good ReferenceSample
        self.reference_ns = None
        self.references = {}              # lockstep: stamp ns -> ReferenceSample
        self.invalid = {}                 # "state"/"reference" -> detail of the last rejected message
        self.last_output = None
        self.sequence = 0
        self.next_log_ns = 0
        self.first_log_ns = 0 if self.mode == "lockstep" else None
        self.pending_gains = None
        self.control_msg = ControlInput()
        self.status_msg = ControllerStatus()
        self.zero_tau = np.zeros(self.r)
        self.last_waiting_status = 0.0

        # when update runs (mode x trigger): affine_nh_ros.pacer
        self.pacer = make_controller_pacer(self, self.mode, self.trigger, self.control_rate_hz, self.timer_phase)
        self.entities = []                # created by on_configure, destroyed by on_cleanup
        self.exit_code = 0
        self.done = Future()              # completed when finalized: the process ends (end_when_finalized)
        self.get_logger().info("unconfigured: waiting for configure, then activate (scripts/lifecycle.sh "
                               "controller_node configure; scripts/run_sim.sh drives both)")

    # ---- lifecycle --------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """The topics (publishers silent unless active) and ~/reset; inputs are held from here on."""
        self.control_pub = self.create_lifecycle_publisher(ControlInput, CONTROL_INPUT_TOPIC, output_qos(self.mode))
        self.status_pub = self.create_lifecycle_publisher(ControllerStatus, CONTROLLER_STATUS_TOPIC,
                                                          output_qos(self.mode))
        self.entities = [self.control_pub, self.status_pub,
                         self.create_subscription(ConstrainedState, STATE_TOPIC, self.on_state, input_qos(self.mode)),
                         self.create_subscription(Reference, REFERENCE_TOPIC, self.on_reference, input_qos(self.mode)),
                         self.create_service(Trigger, "~/reset", self.on_reset)]
        self.get_logger().info(
            f"adaptive controller on {self.model.describe()} (nominal model), mode={self.mode}, "
            f"{self.control_rate_hz:g} Hz, gains {self._gains_text(self.controller.gains, self.controller.options)}")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """From t = 0 of eq. (19) (mu = 0, theta_hat = theta_hat0): what was integrated before is not resumed."""
        self.controller.reset()
        self.sequence, self.last_output, self.next_log_ns = 0, None, 0
        self.first_log_ns = 0 if self.mode == "lockstep" else None
        result = super().on_activate(state)       # the publishers first: the pacer's first period publishes
        self.pacer.start()
        self.get_logger().info("active: integrators at t = 0 of eq. (19), commanding")
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_commanding("deactivated")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if state.label == "active":
            self._stop_commanding("shutting down")
            super().on_deactivate(state)
        if self.entities:
            self._release()
        end_when_finalized(self)
        return TransitionCallbackReturn.SUCCESS

    def _stop_commanding(self, why: str) -> None:
        """Stop the pacer. Realtime: one tau = 0, since the plant holds the last tau (zero-order hold,
        for up to its command_timeout); lockstep: nothing, the plant waits for the next answer."""
        self.pacer.stop()
        if self.mode == "realtime" and self.sequence > 0:
            now_ns = self.get_clock().now().nanoseconds
            self.publish_control(self.zero_tau, now_ns)
            self.publish_status(ControllerStatus.STATUS_WAITING, f"{why}: tau = 0, no command until activated",
                                now_ns, self.state_ns or 0, tau=self.zero_tau)
        self.get_logger().info(f"{why}: {'tau = 0 sent, ' if self.mode == 'realtime' else ''}no command until activated")

    def _release(self) -> None:
        """Destroy what on_configure created."""
        self.destroy_lifecycle_publisher(self.control_pub)
        self.destroy_lifecycle_publisher(self.status_pub)
        for entity in self.entities[2:]:
            if isinstance(entity, Subscription):
                self.destroy_subscription(entity)
            else:
                self.destroy_service(entity)
        self.entities = []

    # ---- inputs -----------------------------------------------------------------------------
    def _reject(self, kind: str, exc: Exception) -> None:
        self.invalid[kind] = str(exc)
        text = f"{kind} rejected: {exc}; keeping the last good {kind}"
        if kind == "state":      # one throttle per kind (rclpy throttles per call site)
            self.get_logger().warning(text, throttle_duration_sec=1.0)
        else:
            self.get_logger().warning(text, throttle_duration_sec=1.0)

    def on_state(self, msg: ConstrainedState) -> None:
        try:
            stamp_ns, state = state_from_msg(msg, self.model)
        except InvalidInputError as exc:
            self._reject("state", exc)
            if self.mode == "lockstep":
                self.publish_status(ControllerStatus.STATUS_INVALID_INPUT, self.invalid["state"],
                                    stamp_ns=self._stamp_of(msg), state_stamp_ns=self.state_ns or 0)
            return
        self.invalid.pop("state", None)
        self.state, self.state_ns = state, stamp_ns
        self.pacer.on_state(stamp_ns)

    def on_reference(self, msg: Reference) -> None:
        try:
            stamp_ns, sample = reference_from_msg(msg, self.model)
        except InvalidInputError as exc:
            self._reject("reference", exc)
            return
        self.invalid.pop("reference", None)
        if self.mode == "lockstep":
            self.references[stamp_ns] = sample      # published up to 64 periods ahead of the state
            if len(self.references) > self.MAX_REFERENCES:   # no state is coming for these: keep the newest
                del self.references[min(self.references)]
        else:
            self.reference, self.reference_ns = sample, stamp_ns
        self.pacer.on_reference(stamp_ns)

    @staticmethod
    def _stamp_of(msg) -> int:
        return msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec

    # ---- the step the pacer calls ----------------------------------------------------------
    def update(self, time_ns: int, period_ns: int) -> bool:
        """One control period at time_ns (lockstep: the state stamp t_k); True when a command went out."""
        if self.mode == "lockstep":       # the state and the reference stamped t_k
            reference = self.references.pop(time_ns, None)
            if reference is None:
                return False
            self.compute(self.state, reference, now_ns=time_ns, reference_ns=time_ns)
            return True
        return self.realtime_step(time_ns, compute=True)

    def watch(self, time_ns: int) -> None:
        """Realtime: the missing and stale input checks alone (trigger state, between states)."""
        self.realtime_step(time_ns, compute=False)

    def resend(self) -> None:
        """Lockstep: the plant re-published a state already answered: the same command again."""
        self.control_pub.publish(self.control_msg)

    # ---- realtime ---------------------------------------------------------------------------
    def realtime_step(self, now_ns: int, compute: bool) -> bool:
        """Check for missing or stale input (status, tau = 0); compute when asked and all is fresh.

        Returns True when a command went out (computed, or tau = 0 for stale input), False when
        the controller is still waiting for its first state and reference.
        """
        if self.state is None or self.reference is None:
            if time.monotonic() - self.last_waiting_status > 0.1:
                self.last_waiting_status = time.monotonic()
                missing = " and ".join(name for name, value in (("state", self.state), ("reference", self.reference))
                                       if value is None)
                self.publish_status(ControllerStatus.STATUS_WAITING, f"no {missing} received yet",
                                    stamp_ns=now_ns, state_stamp_ns=self.state_ns or 0)
            return False
        state_age = (now_ns - self.state_ns) / NS_PER_S
        reference_age = (now_ns - self.reference_ns) / NS_PER_S
        if state_age > self.state_timeout:
            self.publish_zero(ControllerStatus.STATUS_STALE_STATE,
                              f"state is {state_age * 1e3:.1f} ms old (state_timeout {self.state_timeout * 1e3:g} ms)",
                              now_ns, state_age, reference_age)
            return True
        if reference_age > self.reference_timeout:
            self.publish_zero(ControllerStatus.STATUS_STALE_REFERENCE,
                              f"reference is {reference_age * 1e3:.1f} ms old "
                              f"(reference_timeout {self.reference_timeout * 1e3:g} ms)",
                              now_ns, state_age, reference_age)
            return True
        if compute:
            self.compute(self.state, self.reference, now_ns, self.reference_ns)
        return compute

    # ---- one control period -----------------------------------------------------------------
    def compute(self, state, reference, now_ns: int, reference_ns: int) -> None:
        """controller.update on the given state and reference; publish tau and the status."""
        state_age = (now_ns - self.state_ns) / NS_PER_S
        reference_age = (now_ns - reference_ns) / NS_PER_S
        start = time.perf_counter()
        try:
            output = self.controller.update(state.q, state.q_dot, state.z, state.z_dot, state.multiplier, reference)
        except SingularInputMatrixError as exc:
            self.publish_zero(ControllerStatus.STATUS_SINGULAR_INPUT_MATRIX, str(exc), now_ns, state_age,
                              reference_age, time.perf_counter() - start)
            return
        except AffineNHError as exc:      # InvalidInputError, or a non-finite tau caught by the core
            self.publish_zero(ControllerStatus.STATUS_INVALID_INPUT, str(exc), now_ns, state_age,
                              reference_age, time.perf_counter() - start)
            return
        compute_time = time.perf_counter() - start
        tau = output.tau
        if not np.all(np.isfinite(tau)):  # the core guarantees this; never publish a non-finite tau
            self.publish_zero(ControllerStatus.STATUS_INVALID_INPUT, f"non-finite tau {tau}", now_ns,
                              state_age, reference_age, compute_time)
            return
        self.last_output = output
        self.publish_control(tau, now_ns)
        status, detail = ControllerStatus.STATUS_OK, ""
        if self.invalid:
            status = ControllerStatus.STATUS_INVALID_INPUT
            detail = "; ".join(f"{kind} rejected ({text}): using the last good {kind}"
                               for kind, text in self.invalid.items())
        self.publish_status(status, detail, now_ns, self.state_ns, output, tau, compute_time, state_age, reference_age)
        if self.log_period > 0 and now_ns >= self.next_log_ns:
            if self.first_log_ns is None:
                self.first_log_ns = self.state_ns
            self.next_log_ns = now_ns + int(self.log_period * NS_PER_S)
            t = (self.state_ns - self.first_log_ns) / NS_PER_S
            self.get_logger().info(f"t = {t:.3f} s  |e1| = {np.linalg.norm(output.e1):.3e}  "
                                   f"theta_hat = {output.theta_hat:.4f}  tau = {np.array2string(tau, precision=4)}")

    def publish_control(self, tau, now_ns: int) -> None:
        fill_control_input_msg(self.control_msg, tau, now_ns, self.state_ns, self.sequence)
        self.sequence += 1
        self.control_pub.publish(self.control_msg)

    def publish_zero(self, status: int, detail: str, now_ns: int, state_age: float, reference_age: float,
                     compute_time: float = 0.0) -> None:
        """tau = 0 with a non-OK status (stale, singular, invalid); the integrators are untouched."""
        self.get_logger().warning(f"tau = 0: {detail}", throttle_duration_sec=1.0)
        self.publish_control(self.zero_tau, now_ns)
        self.publish_status(status, detail, now_ns, self.state_ns, None, self.zero_tau, compute_time,
                            state_age, reference_age)

    def publish_status(self, status: int, detail: str, stamp_ns: int, state_stamp_ns: int, output=None,
                       tau=None, compute_time: float = 0.0, state_age: float = 0.0,
                       reference_age: float = 0.0) -> None:
        """ControllerStatus; the signal arrays are empty in a period where the controller did not run."""
        msg = self.status_msg            # one message, refilled every period (no allocation)
        ns_to_stamp(stamp_ns, msg.header.stamp)
        ns_to_stamp(state_stamp_ns, msg.state_stamp)
        msg.sequence = max(self.sequence - 1, 0)
        if output is not None:
            msg.e1 = to_msg_array(output.e1)
            msg.e1_dot = to_msg_array(output.e1_dot)
            msg.e2 = to_msg_array(output.e2)
            msg.mu = to_msg_array(output.mu)
            msg.multiplier_error = to_msg_array(output.multiplier_error)
            msg.multiplier_command = to_msg_array(output.multiplier_command)
        else:
            msg.e1 = msg.e1_dot = msg.e2 = msg.mu = msg.multiplier_error = msg.multiplier_command = _EMPTY
        msg.theta_hat = float(self.controller.theta_hat)
        msg.saturated = bool(output is not None and output.saturated)
        msg.adaptation_frozen = bool(output is not None and output.adaptation_frozen)
        msg.tau = _EMPTY if tau is None else to_msg_array(tau)
        msg.compute_time = float(compute_time)
        msg.state_age = float(state_age)
        msg.reference_age = float(reference_age)
        msg.status = int(status)
        msg.detail = detail
        self.status_pub.publish(msg)

    # ---- reset and gains --------------------------------------------------------------------
    def on_reset(self, request, response):
        self.controller.reset()      # the state already answered stays answered: t = 0 is the next one
        self.sequence = 0
        self.last_output = None
        response.success = True
        response.message = (f"integrators reset: the next period is t = 0 of eq. (19) (mu = 0, "
                            f"theta_hat = {self.controller.gains.theta_hat0:g})")
        self.get_logger().info(response.message)
        return response

    def validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Accept a change of gains and robust options only if the core validates the whole new set
        (Theorem 1's conditions, the options against the gains and the model)."""
        if not any(p.name in GAIN_KEYS + OPTION_KEYS for p in parameters):
            return SetParametersResult(successful=True)
        try:
            candidate = self.params.candidate(parameters)
            gains = build_gains(candidate)
            options = build_robust_options(candidate).validate(self.model.k, self.model.r, gains.theta_hat0,
                                                               self.controller.control_period)
        except ConfigError as exc:
            self.get_logger().warning(f"gain change rejected: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        self.pending_gains = (gains, options)
        return SetParametersResult(successful=True)

    def apply_parameters(self, parameters: list[Parameter]) -> None:
        """Called once the parameters are set: switch gains and options at once, between two periods."""
        if self.pending_gains is None:
            return
        (gains, options), self.pending_gains = self.pending_gains, None
        self.controller.set_options(options, gains)
        self.get_logger().info(f"gains changed: {self._gains_text(gains, options)}")

    @staticmethod
    def _gains_text(gains, options=None) -> str:
        text = ", ".join(f"{k}={getattr(gains, k):g}" for k in ("alpha1", "alpha2", "ks", "k_lambda", "gamma",
                                                                "theta_hat0"))
        if options is not None and options.active:
            text += (f"; robust options boundary_layer={list(options.boundary_layer)}, adaptation_dead_zone="
                     f"{options.adaptation_dead_zone:g}, theta_hat_max={options.theta_hat_max:g}, leakage="
                     f"{options.leakage:g}, tau_limit={list(options.tau_limit)}")
        return text


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
