"""The node suite over real DDS: plant_node, trajectory_node and controller_node as separate processes.

- lock-step paper run: tau equals the offline closed loop of affine_nh_core to 0.0, ||e1|| falls >= 1000x
- real-time run at 1 kHz converges; the controller's measured periods are printed
- stale state -> tau = 0 and the stale status, recovery when states return
- trigger arrival: one command per timer period, computed as the state arrives
- realtime plant: zero tau after command_timeout without commands (said once), commands again after
- realtime trajectory node: a state publisher that sends no state is said, not a silent absence of reference
- NaN / inf / wrong-length messages rejected (field named), last good state kept, tau finite
- a rejected gain change leaves the old gains in force; an accepted one applies; ~/reset
- --params-file and -p override the YAML configuration, under the same key names
- invalid start-up parameters stop the node with a message naming the parameter
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("affine_nh_msgs.msg")

from affine_nh_core.closed_loop import run_closed_loop  # noqa: E402
from affine_nh_core.config import build_controller, build_gains, build_model, build_reference, load_config  # noqa: E402
from affine_nh_core.plant import ConstrainedPlant  # noqa: E402
from affine_nh_msgs.msg import ConstrainedState, ControlInput, ControllerStatus, Reference  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import Odometry, Path  # noqa: E402
from nodes_probe import NS, Probe  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

pytestmark = pytest.mark.ros

CONTROL = f"{NS}/control_input"
STATUS = f"{NS}/controller_status"
STATE = f"{NS}/state"
REFERENCE = f"{NS}/reference"


def ns_of(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def stamp_from_ns(ns: int, stamp) -> None:
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


# ---------------------------------------------------------------------------------------------
# lock-step: the three nodes equal the offline loop
def test_lockstep_paper_run_equals_offline_loop(ros_process):
    config = load_config()                       # config/paper.yaml == the built-in Section 4
    K = config.samples
    offline = run_closed_loop(config)
    with Probe() as probe:
        probe.record(CONTROL, ControlInput)
        probe.record(STATUS, ControllerStatus)
        probe.record(STATE, ConstrainedState)
        probe.record(f"{NS}/pose", PoseStamped)
        probe.record(f"{NS}/odom", Odometry)
        probe.record("/clock", Clock)
        probe.record(f"{NS}/desired_path", Path, latched=True)
        ros_process("affine_nh_controller", "controller_node", "--ros-args", "-p", "mode:=lockstep")
        ros_process("affine_nh_controller", "trajectory_node", "--ros-args", "-p", "mode:=lockstep")
        probe.wait_for_publisher(CONTROL)
        probe.wait_for_publisher(REFERENCE)
        time.sleep(1.0)                          # let the controller's writer match the probe too
        t0 = time.monotonic()
        # the probe records like recorder_node, so the plant starts time only once the probe's readers on
        # state, pose, odom and /clock are matched too (volatile: a state sent before would be lost to it)
        plant = ros_process("affine_nh_sim", "plant_node", "--ros-args", "-p", "mode:=lockstep",
                            "-p", "wait_for_recorder:=true")
        assert plant.wait(timeout=240) == 0, plant.describe()
        wall = time.monotonic() - t0
        try:
            probe.wait_for(lambda: probe.count(STATUS) >= K and probe.count(STATE) >= K, 10.0, "the last messages")
        except AssertionError as exc:
            raise AssertionError(f"{exc}: received {probe.count(STATE)} states, {probe.count(CONTROL)} controls, "
                                 f"{probe.count(STATUS)} statuses of {K}") from None
        controls = probe.messages(CONTROL)
        statuses = probe.messages(STATUS)
        states = probe.messages(STATE)
        poses = probe.messages(f"{NS}/pose")
        paths = probe.messages(f"{NS}/desired_path")

    print(f"\nlock-step paper run: {K} periods in {wall:.1f} s wall incl. start-up "
          f"({config.run.duration / wall:.2f} simulated s per wall s)")
    # one answer per state stamp t_k = k Ts (a re-published state gets the same answer again)
    tau_by_k = {}
    for msg in controls:
        k = round(ns_of(msg.state_stamp) * 1e-9 * config.run.control_rate_hz)
        tau = np.array(msg.tau)
        if k in tau_by_k:
            assert np.array_equal(tau_by_k[k], tau), f"two different taus for t_{k}"
        tau_by_k[k] = tau
    assert sorted(tau_by_k) == list(range(K)), f"missing control periods: {K - len(tau_by_k)} of {K}"
    tau = np.array([tau_by_k[k] for k in range(K)])
    err = np.max(np.abs(tau - offline.tau))
    print(f"max |tau_ros - tau_offline| = {err:.3g} over {K} periods")
    # bit for bit: the offline loop is the paper's law to 0.0 (test_core_robust.py), so the nodes are too
    assert err == 0.0

    # the states are the offline rows too, stamped t_k
    q = {round(ns_of(m.header.stamp) * 1e-9 * config.run.control_rate_hz): np.array(m.q) for m in states}
    assert sorted(q) == list(range(K))
    assert np.max(np.abs(np.array([q[k] for k in range(K)]) - offline.q)) <= 1e-9

    # ||e1|| falls by >= 1000x (controller_status, stamped with the state's t_k)
    e1 = {round(ns_of(m.state_stamp) * 1e-9 * config.run.control_rate_hz): np.array(m.e1) for m in statuses}
    assert all(m.status == ControllerStatus.STATUS_OK for m in statuses)
    assert all(ns_of(m.header.stamp) == ns_of(m.state_stamp) for m in statuses)
    assert all(np.array_equal(np.array(m.tau), tau_by_k[k]) for m, k in
               ((m, round(ns_of(m.state_stamp) * 1e-9 * config.run.control_rate_hz)) for m in statuses))
    ratio = np.linalg.norm(e1[0]) / np.linalg.norm(e1[K - 1])
    print(f"||e1||: {np.linalg.norm(e1[0]):.4g} at 0 s -> {np.linalg.norm(e1[K - 1]):.3g} at "
          f"{(K - 1) / config.run.control_rate_hz:g} s ({ratio:.0f}x)")
    assert ratio >= 1000.0

    # standard-tool views: the pose is the state's planar pose (boat q = [y, x, theta])
    assert poses, "no pose published"
    last = poses[-1]
    k = round(ns_of(last.header.stamp) * 1e-9 * config.run.control_rate_hz)
    assert last.pose.position.x == pytest.approx(q[k][1], abs=1e-12)
    assert last.pose.position.y == pytest.approx(q[k][0], abs=1e-12)
    assert 2.0 * math.atan2(last.pose.orientation.z, last.pose.orientation.w) == pytest.approx(q[k][2], abs=1e-9)
    assert paths and len(paths[-1].poses) > 100


# ---------------------------------------------------------------------------------------------
# real time at 1 kHz
def test_realtime_run_converges_and_reports_periods(ros_process, capsys):
    duration = 8.0
    args = ["--ros-args", "-p", "mode:=realtime", "-p", f"run.duration:={duration}"]
    with Probe() as probe:
        probe.record(STATUS, ControllerStatus)
        ros_process("affine_nh_controller", "controller_node", *args)
        ros_process("affine_nh_controller", "trajectory_node", *args)
        probe.wait_for_publisher(STATUS)
        time.sleep(0.5)
        plant = ros_process("affine_nh_sim", "plant_node", *args)
        assert plant.wait(timeout=60) == 0, plant.describe()
        time.sleep(0.2)
        statuses = probe.messages(STATUS)

    ok = [m for m in statuses if m.status == ControllerStatus.STATUS_OK]
    # (how many periods a loaded machine fits into 8 s is a benchmark figure, not a test assertion)
    assert len(ok) > 100, f"only {len(ok)} OK periods"
    for m in statuses:
        assert all(math.isfinite(v) for v in m.tau)
    stamps = np.array([ns_of(m.header.stamp) for m in statuses if m.status != ControllerStatus.STATUS_WAITING])
    periods = np.diff(stamps) * 1e-9
    compute = np.array([m.compute_time for m in ok])
    ages = np.array([m.state_age for m in ok])
    e1 = np.array([np.linalg.norm(m.e1) for m in ok])
    t_ok = (np.array([ns_of(m.state_stamp) for m in ok]) - ns_of(ok[0].state_stamp)) * 1e-9
    with capsys.disabled():
        print(f"\nreal-time controller at 1 kHz over {duration:g} s ({len(periods)} periods): period mean "
              f"{periods.mean() * 1e3:.3f} ms, p50 {np.percentile(periods, 50) * 1e3:.3f} ms, p99 "
              f"{np.percentile(periods, 99) * 1e3:.3f} ms, max {periods.max() * 1e3:.3f} ms, "
              f"{100.0 * np.mean(periods > 1.5e-3):.2f}% longer than 1.5 ms; compute p50 "
              f"{np.percentile(compute, 50) * 1e6:.0f} us; state age p50 {np.percentile(ages, 50) * 1e3:.3f} ms; "
              f"||e1|| {e1[0]:.3g} -> {e1[-1]:.3g}")
    # converges (a looser bound than lock-step: jitter, late periods on a loaded machine, and the plant
    # integrates on its own timer): the median over the last second is 10x below the start
    tail = e1[t_ok > t_ok[-1] - 1.0]
    assert np.median(tail) < e1[0] / 10.0


# ---------------------------------------------------------------------------------------------
# helpers: the test as plant and trajectory for a controller on its own
def state_msg(q, q_dot, z, z_dot, stamp_ns: int) -> ConstrainedState:
    msg = ConstrainedState()
    stamp_from_ns(stamp_ns, msg.header.stamp)
    msg.header.frame_id = "world"
    msg.system = "boat_on_river"
    msg.q, msg.q_dot, msg.z, msg.z_dot = list(q), list(q_dot), list(z), list(z_dot)
    msg.multiplier, msg.constraint_residual = [0.0], [0.0]
    return msg


class FakePlant:
    """Publishes a fixed valid paper state and the paper reference sample, stamped now, at `rate`."""

    def __init__(self, probe: Probe, rate: float = 200.0):
        config = load_config()
        self.probe = probe
        self.state_pub = probe.publisher(ConstrainedState, STATE)
        self.ref_pub = probe.publisher(Reference, REFERENCE)
        self.publish_state = True
        self.publish_reference = True
        self.mutate = None                     # callable(msg) that spoils the next states
        sample = build_reference(config).sample(0.0)
        self.ref = Reference()
        self.ref.z_d, self.ref.z_d_dot = list(sample.z_d), list(sample.z_d_dot)
        self.ref.z_d_ddot, self.ref.z_d_dddot = list(sample.z_d_ddot), list(sample.z_d_dddot)
        self.ref.multiplier_d = list(sample.multiplier_d)
        p = config.plant
        self.q, self.q_dot = [-1.0, 0.0, 0.5], [0.5 * math.sin(0.5), 0.5 * math.cos(0.5), 0.5]
        self.z, self.z_dot = list(p.z0), list(p.z_dot0)
        self.good_stamps: list[int] = []
        self.timer = probe.timer(1.0 / rate, self.tick)

    def state_msg(self, stamp_ns: int) -> ConstrainedState:
        return state_msg(self.q, self.q_dot, self.z, self.z_dot, stamp_ns)

    def tick(self) -> None:
        now = self.probe.now_ns()
        if self.publish_reference:
            stamp_from_ns(now, self.ref.header.stamp)
            self.ref_pub.publish(self.ref)
        if self.publish_state:
            msg = self.state_msg(now)
            if self.mutate is not None:
                self.mutate(msg)
            else:
                self.good_stamps.append(now)
            self.state_pub.publish(msg)


def wait_statuses(probe: Probe, since: float, predicate, timeout: float, what: str) -> list:
    deadline = time.monotonic() + timeout
    while True:
        msgs = [m for m in probe.messages(STATUS, since) if predicate(m)]
        if msgs:
            return msgs
        if time.monotonic() > deadline:
            got = probe.messages(STATUS, since)[-3:]
            raise AssertionError(f"no status {what} within {timeout} s; last: "
                                 f"{[(m.status, m.detail) for m in got]}")
        time.sleep(0.05)


# ---------------------------------------------------------------------------------------------
def test_stale_state_gives_zero_tau_and_recovers(ros_process):
    with Probe() as probe:
        probe.record(STATUS, ControllerStatus)
        probe.record(CONTROL, ControlInput)
        ros_process("affine_nh_controller", "controller_node", "--ros-args", "-p", "mode:=realtime",
                    "-p", "state_timeout:=0.1", "-p", "reference_timeout:=0.1")
        probe.wait_for_subscriber(STATE)
        plant = FakePlant(probe)
        wait_statuses(probe, time.monotonic(), lambda m: m.status == ControllerStatus.STATUS_OK, 20, "OK")
        time.sleep(0.5)
        ok_controls = probe.messages(CONTROL)
        assert any(np.any(np.array(m.tau) != 0.0) for m in ok_controls)

        plant.publish_state = False                         # the state stops; references keep coming
        stop = time.monotonic()
        stale = wait_statuses(probe, stop, lambda m: m.status == ControllerStatus.STATUS_STALE_STATE, 5, "stale")
        assert "state" in stale[0].detail and stale[0].state_age > 0.1
        assert np.all(np.array(stale[0].tau) == 0.0)
        time.sleep(0.5)
        window = time.monotonic()
        time.sleep(0.3)
        during = [m for m in probe.messages(CONTROL, window)]
        assert during, "no ControlInput while the state is stale"
        assert all(np.all(np.array(m.tau) == 0.0) for m in during), "tau must be zero while the state is stale"

        plant.publish_state = True                          # the state returns
        back = time.monotonic()
        ok = wait_statuses(probe, back, lambda m: m.status == ControllerStatus.STATUS_OK, 5, "OK after recovery")
        assert ok[0].state_age < 0.1 and len(ok[0].e1) == 2
        time.sleep(0.3)
        after = probe.messages(CONTROL, back)
        assert any(np.any(np.array(m.tau) != 0.0) for m in after), "control must resume after the state returns"
        assert all(np.all(np.isfinite(m.tau)) for m in after)


def test_arrival_trigger_one_command_per_period_computed_on_the_state(ros_process):
    """Realtime, trigger arrival: one command per timer period, computed when the period's state comes."""
    rate = 50.0                                          # controller periods of 20 ms
    with Probe() as probe:
        probe.record(CONTROL, ControlInput)
        ros_process("affine_nh_controller", "controller_node", "--ros-args", "-p", "mode:=realtime",
                    "-p", f"run.control_rate_hz:={rate}", "-p", "trigger:=arrival", "-p", "state_timeout:=0.5",
                    "-p", "reference_timeout:=0.5")
        probe.wait_for_subscriber(STATE)
        fast = FakePlant(probe, rate=200.0)              # four states per period: still one command each
        probe.wait_for(lambda: probe.count(CONTROL) >= 10, 20.0, "the first commands")
        start = time.monotonic()
        time.sleep(2.0)
        commands = probe.messages(CONTROL, start)
        expected = 2.0 * rate
        print(f"\nstates at 200 Hz, controller at {rate:g} Hz: {len(commands)} commands in 2 s")
        assert 0.6 * expected <= len(commands) <= 1.3 * expected, f"{len(commands)} commands, expected ~{expected:g}"

        fast.publish_state = fast.publish_reference = False
        slow = FakePlant(probe, rate=10.0)               # a state every fifth period: the others at the deadline
        time.sleep(0.5)
        start = time.monotonic()
        time.sleep(3.0)
        slow.publish_state = False
        commands = probe.messages(CONTROL, start)
        stamps = set(slow.good_stamps)
        first_answer = {}
        for msg in commands:
            state_ns = ns_of(msg.state_stamp)
            if state_ns in stamps and state_ns not in first_answer:
                first_answer[state_ns] = (ns_of(msg.header.stamp) - state_ns) * 1e-9
        delays = np.array(sorted(first_answer.values()))
        print(f"states at 10 Hz: {len(commands)} commands in 3 s, {delays.size} states answered; delay from the "
              f"state's stamp to its first command: median {np.median(delays) * 1e3:.2f} ms, "
              f"max {delays.max() * 1e3:.2f} ms")
        assert 0.6 * 3.0 * rate <= len(commands) <= 1.3 * 3.0 * rate, "the deadline ticks must compute too"
        assert delays.size >= 20
        # computed on arrival, not at the next tick (with trigger timer a state waits for the tick, up to a
        # period: 11.8 ms for every state in one run here, where arrival gave a median of 1.06 ms)
        assert np.mean(delays < 0.5 / rate) >= 0.8, f"delays {np.round(delays * 1e3, 2)} ms"


def test_plant_applies_zero_tau_after_command_timeout_and_logs_it_once(ros_process):
    """Realtime plant_node: no ControlInput for command_timeout -> zero tau (checked against the core's plant
    from a published state), said once per silence, not every period; commands are applied again when they return."""
    config = load_config()
    model = build_model(config)
    period = 1.0 / config.run.control_rate_hz

    def coast(first: ConstrainedState, last: ConstrainedState):
        """(periods, state): the core's plant from `first` with tau = 0 up to the stamp of `last`."""
        steps = round((ns_of(last.header.stamp) - ns_of(first.header.stamp)) * 1e-9 / period)
        plant = ConstrainedPlant(model, first.q, first.z, first.z_dot, config.run.integrator_dt,
                                 method=config.plant.integrator)
        for _ in range(steps):
            plant.advance(np.zeros(model.r), period)
        return steps, plant.state

    with Probe() as probe:
        probe.record(STATE, ConstrainedState)
        control_pub = probe.publisher(ControlInput, CONTROL)
        command = ControlInput()
        command.tau = [2.0, 0.5]
        sending = [True]

        def send() -> None:
            if sending[0]:
                stamp_from_ns(probe.now_ns(), command.header.stamp)
                stamp_from_ns(probe.now_ns(), command.state_stamp)
                control_pub.publish(command)

        probe.timer(0.01, send)          # the probe is the plant's controller (it waits for one)
        plant = ros_process("affine_nh_sim", "plant_node", "--ros-args", "-p", "mode:=realtime",
                            "-p", "run.duration:=60.0", "-p", "command_timeout:=0.2", "-p", "pose_rate_hz:=0.0")
        plant.wait_for_output(r"controller found: running", 30)
        time.sleep(1.0)
        for episode in range(2):
            sending[0] = False           # silence: longer than the timeout
            silence = time.monotonic()
            time.sleep(1.2)
            quiet = [m for m in probe.messages(STATE, silence + 0.5)]
            sending[0] = True
            time.sleep(0.6)
            assert len(quiet) > 100, f"only {len(quiet)} states in the silence"
            last = quiet[-1]
            steps, offline = coast(quiet[0], last)
            err = max(np.max(np.abs(offline.q - np.array(last.q))), np.max(np.abs(offline.z_dot - np.array(last.z_dot))))
            print(f"\nsilence {episode + 1}: {steps} plant periods integrated with zero tau; "
                  f"|core - plant_node| = {err:.3g}")
            assert err <= 1e-9, f"the plant did not apply zero tau during the silence (difference {err:.3g})"
        out = plant.output()
        assert out.count("applying zero tau") == 2, out        # once per silence of ~1200 periods
        assert out.count("control_input resumed") == 2, out
        # and the commands were applied again after each silence: not the zero-tau motion
        after = [m for m in probe.messages(STATE, time.monotonic() - 0.4)]
        _, coasting = coast(after[0], after[-1])
        assert np.max(np.abs(coasting.z_dot - np.array(after[-1].z_dot))) > 1e-3


def test_realtime_trajectory_warns_while_a_state_publisher_sends_no_state(ros_process):
    """Realtime, the reference starts at the first state: while a publisher on state is there (a plant that waits
    for its controller: none here) and no state comes, trajectory_node says so, instead of publishing nothing
    silently (a fresh-clone CI run had no reference at all and no word of why)."""
    args = ["--ros-args", "-p", "mode:=realtime", "-p", "run.duration:=60.0"]
    plant = ros_process("affine_nh_sim", "plant_node", *args)
    trajectory = ros_process("affine_nh_controller", "trajectory_node", *args)
    plant.wait_for_output(r"waiting for controller_node", 60)
    trajectory.wait_for_output(r"state subscription matched 1 publisher\(s\); waiting for the first state", 60)
    trajectory.wait_for_output(r"no state received \d+\.\d s after a publisher on /affine_nh/state appeared on the "
                               r"graph \(1 there, 1 matched by this subscription\): no reference is published", 60)
    assert "first state received" not in trajectory.output(), trajectory.output()


def test_bad_messages_rejected_last_good_state_kept(ros_process):
    with Probe() as probe:
        probe.record(STATUS, ControllerStatus)
        probe.record(CONTROL, ControlInput)
        controller = ros_process("affine_nh_controller", "controller_node", "--ros-args", "-p", "mode:=realtime",
                                 "-p", "state_timeout:=5.0", "-p", "reference_timeout:=5.0")
        probe.wait_for_subscriber(STATE)
        plant = FakePlant(probe)
        wait_statuses(probe, time.monotonic(), lambda m: m.status == ControllerStatus.STATUS_OK, 20, "OK")

        def set_q1_nan(msg):
            msg.q = [msg.q[0], float("nan"), msg.q[2]]

        def set_z_dot_inf(msg):
            msg.z_dot = [float("inf"), msg.z_dot[1]]

        def set_q_short(msg):
            msg.q = [msg.q[0], msg.q[1]]

        def set_multiplier_long(msg):
            msg.multiplier = [0.0, 1.0]

        def set_other_system(msg):
            msg.system = "wheeled_robot"

        cases = [(set_q1_nan, "state.q[1]"), (set_z_dot_inf, "state.z_dot[0]"), (set_q_short, "state.q"),
                 (set_multiplier_long, "state.multiplier"), (set_other_system, "state.system")]
        for mutate, field in cases:
            last_good = plant.good_stamps[-1]
            plant.mutate = mutate
            since = time.monotonic()
            bad = wait_statuses(probe, since, lambda m, f=field: m.status == ControllerStatus.STATUS_INVALID_INPUT
                                and f in m.detail, 5, f"invalid input naming {field}")
            time.sleep(0.2)
            last_good = plant.good_stamps[-1]
            during = probe.messages(CONTROL, time.monotonic() - 0.15)
            assert during, "the controller must keep running on the last good state"
            # the controller keeps a good state it received (in realtime it reads the newest sample, so
            # a good state overtaken by a bad one before it was read is not the one kept)
            kept = {ns_of(m.state_stamp) for m in during}
            assert len(kept) == 1 and kept <= set(plant.good_stamps), "tau must come from the last good state"
            assert kept.pop() <= last_good
            for m in during:
                assert all(math.isfinite(v) for v in m.tau)
            assert bad[0].e1 and all(math.isfinite(v) for v in bad[0].tau)
            plant.mutate = None
            resumed = time.monotonic()
            wait_statuses(probe, resumed, lambda m: m.status == ControllerStatus.STATUS_OK, 5, "OK again")
            probe.wait_for(lambda: any(ns_of(m.state_stamp) > last_good for m in probe.messages(CONTROL, resumed)),
                           5.0, "a command from a new good state")

        # a reference with NaN: rejected, named, the last good reference kept
        good_ref = list(plant.ref.z_d)
        plant.ref.z_d = [float("nan"), good_ref[1]]
        bad = wait_statuses(probe, time.monotonic(), lambda m: m.status == ControllerStatus.STATUS_INVALID_INPUT
                            and "reference.z_d[0]" in m.detail, 5, "invalid reference")
        assert all(math.isfinite(v) for v in bad[-1].tau)
        plant.ref.z_d = good_ref
        wait_statuses(probe, time.monotonic(), lambda m: m.status == ControllerStatus.STATUS_OK, 5, "OK again")
        assert controller.running
    log = controller.output()
    assert "state rejected: state.q[1] = nan is not finite" in log
    assert "reference rejected: reference.z_d[0] = nan" in log


# ---------------------------------------------------------------------------------------------
def _double(name: str, value: float) -> ParameterMsg:
    return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))


def test_gain_changes_validated_and_applied_atomically(ros_process):
    """Lock-step controller fed by the test: tau equals an offline controller that gets the same gain changes."""
    config = load_config()
    offline = build_controller(config)
    reference = build_reference(config)
    rate = config.run.control_rate_hz
    node = f"{NS}/controller_node"
    with Probe() as probe:
        probe.record(CONTROL, ControlInput)
        probe.record(STATUS, ControllerStatus)
        ros_process("affine_nh_controller", "controller_node", "--ros-args", "-p", "mode:=lockstep")
        q, q_dot = [-1.0, 0.0, 0.5], [0.5 * math.sin(0.5), 0.5 * math.cos(0.5), 0.5]
        z_dot = [0.5, 0.5]
        state_pub = probe.publisher(ConstrainedState, STATE)
        ref_pub = probe.publisher(Reference, REFERENCE)
        probe.wait_for_subscriber(STATE)
        probe.wait_for_publisher(CONTROL)
        time.sleep(1.0)
        k = 0

        def step(n_steps: int) -> None:
            nonlocal k
            for _ in range(n_steps):
                t_ns = round(k * 1e9 / rate)
                # a state that moves a little each period, so that the integrals matter
                z = [0.5 + 0.01 * k, 0.5]
                msg = state_msg(q, q_dot, z, z_dot, t_ns)
                sample = reference.sample(k / rate)
                ref = Reference()
                stamp_from_ns(t_ns, ref.header.stamp)
                ref.z_d, ref.z_d_dot = list(sample.z_d), list(sample.z_d_dot)
                ref.z_d_ddot, ref.z_d_dddot = list(sample.z_d_ddot), list(sample.z_d_dddot)
                ref.multiplier_d = list(sample.multiplier_d)
                before = probe.count(CONTROL)
                ref_pub.publish(ref)
                state_pub.publish(msg)
                probe.wait_for(lambda: probe.count(CONTROL) > before, 10.0, f"tau for t_{k}")
                got = probe.messages(CONTROL)[-1]
                assert ns_of(got.state_stamp) == t_ns
                want = offline.update(q, q_dot, z, z_dot, [0.0], sample).tau
                assert np.max(np.abs(np.array(got.tau) - want)) <= 1e-12, (
                    f"t_{k}: {list(got.tau)} != {want}; received: "
                    f"{[(ns_of(m.state_stamp), m.sequence, list(m.tau)) for m in probe.messages(CONTROL)]}")
                k += 1

        def get(name: str) -> float:
            res = probe.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=[name]))
            return res.values[0].double_value

        step(5)
        # out of the proof's range: rejected with the reason, the old gains stay in force
        res = probe.call(SetParameters, f"{node}/set_parameters",
                         SetParameters.Request(parameters=[_double("controller.alpha1", 0.3)]))
        assert not res.results[0].successful
        assert "controller.alpha1" in res.results[0].reason
        assert get("controller.alpha1") == 1.0
        step(5)
        # the core's own condition at the edge of the descriptor range (alpha2 > 1, exactly 1 is rejected)
        res = probe.call(SetParameters, f"{node}/set_parameters",
                         SetParameters.Request(parameters=[_double("controller.alpha2", 1.0)]))
        assert not res.results[0].successful and "controller.alpha2: must be > 1" in res.results[0].reason
        # atomic: one bad value rejects the whole set
        res = probe.call(SetParametersAtomically, f"{node}/set_parameters_atomically",
                         SetParametersAtomically.Request(parameters=[_double("controller.alpha1", 1.5),
                                                                     _double("controller.gamma", -1.0)]))
        assert not res.result.successful and "controller.gamma" in res.result.reason
        assert get("controller.alpha1") == 1.0
        step(5)
        # a valid change applies from the next period on
        res = probe.call(SetParameters, f"{node}/set_parameters",
                         SetParameters.Request(parameters=[_double("controller.alpha1", 2.0)]))
        assert res.results[0].successful, res.results[0].reason
        offline.set_gains(build_gains(load_config(overrides={"controller.alpha1": 2.0})))
        step(5)
        # read-only: the plant's model cannot change under a running controller
        res = probe.call(SetParameters, f"{node}/set_parameters",
                         SetParameters.Request(parameters=[_double("controller.nominal_m", 2.0)]))
        assert not res.results[0].successful
        # ~/reset: the next period is t = 0 of eq. (19) again
        res = probe.call(Trigger, f"{node}/reset", Trigger.Request())
        assert res.success
        offline.reset()
        step(3)
        status = probe.messages(STATUS)[-3]
        assert list(status.mu) == [0.0, 0.0] and status.theta_hat == 1.0


# ---------------------------------------------------------------------------------------------
def test_params_file_and_p_override_the_yaml_configuration(ros_process, tmp_path):
    """One configuration: config_file gives the defaults, --params-file and -p override them, same key names."""
    config_file = tmp_path / "boat.yaml"
    config_file.write_text("controller:\n  alpha2: 3.0\n  gamma: 4.0\nrun:\n  duration: 7.0\n")
    params_file = tmp_path / "params.yaml"
    params_file.write_text(f"/affine_nh/controller_node:\n  ros__parameters:\n    config_file: {config_file}\n"
                           f"    controller:\n      ks: 2.5\n      gamma: 6.0\n")
    node = f"{NS}/controller_node"
    with Probe() as probe:
        ros_process("affine_nh_controller", "controller_node", "--ros-args", "-p", "mode:=lockstep",
                    "--params-file", str(params_file), "-p", "controller.k_lambda:=3.5")
        names = ["controller.alpha1", "controller.alpha2", "controller.ks", "controller.gamma",
                 "controller.k_lambda", "run.duration", "config_file"]
        res = probe.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=names), timeout=30.0)
        values = dict(zip(names, res.values))
        got = {name: (v.string_value if v.type == ParameterType.PARAMETER_STRING else v.double_value)
               for name, v in values.items()}
    default = load_config().controller
    assert got == {"controller.alpha1": default.alpha1,      # neither file nor -p: config/paper.yaml's
                   "controller.alpha2": 3.0,                 # config_file
                   "controller.ks": 2.5,                     # --params-file
                   "controller.gamma": 6.0,                  # --params-file over config_file
                   "controller.k_lambda": 3.5,               # -p
                   "run.duration": 7.0,
                   "config_file": str(config_file)}, got


@pytest.mark.parametrize("package, executable, parameter, name", [
    ("affine_nh_controller", "controller_node", "controller.alpha1:=0.3", "controller.alpha1"),
    ("affine_nh_sim", "plant_node", "run.integrator_dt:=0.0003", "run.integrator_dt"),
    ("affine_nh_controller", "trajectory_node", "mode:=fast", "mode"),
    ("affine_nh_sim", "plant_node", "plant.q0:=[0.0, 1.0]", "plant.q0"),
    ("affine_nh_controller", "controller_node", "controller.kss:=2.0", "controller.kss"),   # a typo
])
def test_invalid_startup_parameter_stops_node_naming_it(ros_process, package, executable, parameter, name):
    proc = ros_process(package, executable, "--ros-args", "-p", parameter)
    assert proc.wait(timeout=60) == 2, proc.describe()
    out = proc.output()
    assert f"{executable}: cannot start: parameter {name}" in out, out
    assert "Traceback" not in out
