"""The MAVLink vehicle bridge against the vehicle emulator: real processes, MAVLink over UDP on
127.0.0.1, real DDS. (The ROS-free logic has its unit tests in test_vessel.py and test_mavlink_link.py.)"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from affine_nh_core.vessel import RiverFrame
from mavlink_helpers import (REALTIME_50HZ, Probe, bridge_args, free_udp_port, log, read_record,
                             stamp_s, start_emulator)

pytestmark = pytest.mark.ros

E1_0 = math.hypot(2.0 - 0.5, math.pi / 4 - 0.5)     # paper: z_d(0) - z(0)


@pytest.fixture
def probe(ros_domain):
    from affine_nh_msgs.msg import BridgeStatus, ConstrainedState, ControllerStatus
    from sensor_msgs.msg import Joy
    p = Probe()
    p.record("state", ConstrainedState)
    p.record("bridge_status", BridgeStatus)
    p.record("controller_status", ControllerStatus)
    p.record("vehicle/command", Joy)
    yield p
    p.close()


def _start_loop(ros_process, port, *bridge_extra):
    """controller_node + trajectory_node (realtime, 50 Hz) and the bridge, ready before the vehicle."""
    controller = ros_process("affine_nh_controller", "controller_node", "--ros-args", *REALTIME_50HZ)
    trajectory = ros_process("affine_nh_controller", "trajectory_node", "--ros-args", *REALTIME_50HZ)
    bridge = ros_process("affine_nh_sim", "vehicle_bridge", *bridge_args(port, *bridge_extra))
    for proc, pattern in ((controller, "adaptive controller on"), (trajectory, "reference"),
                          (bridge, "MAVLink connection opened")):
        proc.wait_for_output(pattern, timeout=60)
    time.sleep(2.0)  # DDS discovery between the three before the first state
    return controller, trajectory, bridge


def _ok_rows(probe):
    """(state time since the first OK period, ||e1||, theta_hat) of the controller's OK periods."""
    rows = [(stamp_s(m.state_stamp), float(np.linalg.norm(m.e1)), m.theta_hat)
            for _, m in probe.get("controller_status") if m.status == 0]
    t0 = rows[0][0]
    return np.array([(t - t0, e, th) for t, e, th in rows])


# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("telemetry,bearing,across,origin", [
    ("local_position", 120.0, "port", (5.0, -3.0)),
    ("odometry", -30.0, "starboard", (-2.0, 7.0)),
])
def test_river_frame_and_z_recovery_match_the_emulator_truth(ros_process, probe, tmp_path, telemetry, bearing,
                                                             across, origin):
    """q, q', z, z', lambda and the residual of `state` vs the emulator's true state, sample by sample."""
    port = free_udp_port()
    vehicle = [f"vehicle.downstream_bearing_deg={bearing}", f"vehicle.across={across}",
               f"vehicle.origin_north={origin[0]}", f"vehicle.origin_east={origin[1]}"]
    bridge = ros_process("affine_nh_sim", "vehicle_bridge", *bridge_args(
        port, *sum((["-p", v.replace("=", ":=")] for v in vehicle), []),
        "-p", f"mavlink.telemetry_source:={telemetry}"))
    bridge.wait_for_output("MAVLink connection opened", timeout=60)
    time.sleep(1.0)
    record = tmp_path / "emulator.jsonl"
    # no controller: the boat coasts from the paper's initial state (z' = [0.5, 0.5]) through every heading
    emulator = start_emulator(ros_process, port, record, "--no-hold", "--telemetry", telemetry,
                              *sum((["--vehicle-set", v] for v in vehicle), []))
    probe.wait_for(lambda: len(probe.get("state")) >= 400, 30, "400 states from the bridge")
    emulator.stop()
    truth = [r for r in read_record(record) if r["event"] == "state"]
    walls = np.array([r["wall"] for r in truth])
    errors = {k: 0.0 for k in ("q", "q_dot", "z_dot", "z2", "z1_increment", "multiplier", "residual")}
    first = None
    matched = 0
    for _, msg in probe.get("state"):
        t = stamp_s(msg.header.stamp)
        q, q_dot, z, z_dot = (np.array(getattr(msg, f)) for f in ("q", "q_dot", "z", "z_dot"))
        # the emulator sample this state came from: among those taken within 0.5 s of the stamp (the
        # emulator records its wall clock when it computed the sample, late by its scheduling delay),
        # the one with the same q (the boat moves >= 1 cm per sample, far above the tolerance)
        near = np.flatnonzero(np.abs(walls - t) < 0.5)
        assert near.size, f"bridge stamp {t:.4f} has no emulator sample within 0.5 s"
        i = int(near[np.argmin([np.max(np.abs(q - truth[j]["q"])) for j in near])])
        row = truth[i]
        if first is None:
            first = (z[0], row["z"][0])
        errors["q"] = max(errors["q"], np.max(np.abs(q - row["q"])))
        errors["q_dot"] = max(errors["q_dot"], np.max(np.abs(q_dot - row["q_dot"])))
        errors["z_dot"] = max(errors["z_dot"], np.max(np.abs(z_dot - row["z_dot"])))
        errors["z2"] = max(errors["z2"], abs(z[1] - row["z"][1]))
        errors["z1_increment"] = max(errors["z1_increment"], abs((z[0] - first[0]) - (row["z"][0] - first[1])))
        errors["multiplier"] = max(errors["multiplier"], abs(msg.multiplier[0] - row["multiplier"][0]))
        errors["residual"] = max(errors["residual"], abs(msg.constraint_residual[0]))
        assert msg.multiplier_is_estimate
        matched += 1
    theta_span = truth[-1]["q"][2] - truth[0]["q"][2]
    frame = RiverFrame(origin[0], origin[1], bearing, across)
    # yaw (unwrapped) = b + s (pi/2 - theta): count the +-pi crossings of the reported ATTITUDE yaw
    yaw_unwrapped = [math.radians(bearing) + frame.sign * (math.pi / 2 - r["q"][2]) for r in (truth[0], truth[-1])]
    wraps = abs(math.floor((yaw_unwrapped[1] + math.pi) / (2 * math.pi)) - math.floor((yaw_unwrapped[0] + math.pi) / (2 * math.pi)))
    log(f"{telemetry}, bearing {bearing}, +x {across}: {matched} states vs truth over {theta_span:.2f} rad of "
        f"heading; max errors {errors}")
    assert matched >= 400 and theta_span > 3.0 and wraps >= 1     # through the +-pi wrap of the yaw
    # float32 telemetry fields (LOCAL_POSITION_NED, ATTITUDE, ODOMETRY) bound the agreement
    assert errors["q"] < 1e-4 and errors["q_dot"] < 1e-4 and errors["z_dot"] < 1e-4 and errors["z2"] < 1e-4
    assert errors["z1_increment"] < 2e-4          # trapezoid of z1' at 50 Hz vs the plant's RK4 integral
    assert errors["multiplier"] < 1e-3 and errors["residual"] < 1e-4


# ---------------------------------------------------------------------------------------------
def test_paper_scenario_through_the_bridge(ros_process, probe, tmp_path):
    """controller -> bridge -> emulator at 50 Hz, noise off: ||e1|| falls >= 100x within 30 s, no saturation."""
    port = free_udp_port()
    _start_loop(ros_process, port)
    record = tmp_path / "emulator.jsonl"
    # the controller computes on each new state (trigger:=state), so the telemetry phase does not matter
    start_emulator(ros_process, port, record, "--thruster-time-constant", "0")
    probe.wait_for(lambda: any(m.status == 0 for _, m in probe.get("controller_status")), 30, "the first OK period")
    probe.wait_for(lambda: len(_ok_rows(probe)) and _ok_rows(probe)[-1, 0] >= 30.5, 90,
                   "30 s of control", poll=0.5)
    rows = _ok_rows(probe)
    t, e1 = rows[:, 0], rows[:, 1]
    final = e1[(t >= 28.0) & (t <= 30.0)]
    statuses = [m.status for _, m in probe.get("controller_status")]
    bridge = probe.get("bridge_status")[-1][1]
    # "falls by at least 100x within 30 s": the median of ||e1|| over a 1 s window (50 periods: the sign
    # term of eq. 19 leaves a limit cycle, so single samples dip far lower) reaches E1_0 / 100 before 30 s
    window_medians = [(start, float(np.median(e1[(t >= start) & (t < start + 1.0)])))
                      for start in np.arange(1.0, 29.01, 0.5)]
    best_start, best_median = min(window_medians, key=lambda item: item[1])
    ratio = E1_0 / best_median
    log(f"paper scenario through the bridge: ||e1(0)|| = {e1[0]:.4f} ({E1_0:.4f} in the paper), best 1 s median "
        f"||e1|| = {best_median:.2e} over {best_start:.1f}-{best_start + 1:.1f} s, reduction {ratio:.0f}x; median over "
        f"28-30 s {np.median(final):.2e} ({E1_0 / np.median(final):.0f}x, max {final.max():.2e}); min over 0-30 s "
        f"{e1[t <= 30].min():.2e}; theta_hat(30) = {rows[-1, 2]:.3f}; controller periods OK "
        f"{statuses.count(0)}, stale {statuses.count(2) + statuses.count(3)}; bridge saturated periods "
        f"{bridge.saturation_count}, rejected {bridge.rejected_messages}")
    rows_emulator = read_record(record)
    released = next(r for r in rows_emulator if r["event"] == "state" and not r["held"])
    log(f"emulator released at t = {released['t']:.3f} s in q = {np.round(released['q'], 4).tolist()}, "
        f"z = {np.round(released['z'], 4).tolist()}, z' = {np.round(released['z_dot'], 4).tolist()}")
    # the paper's initial state (config/paper.yaml), one telemetry period after the release at most
    assert np.allclose(released["z"], [0.5, 0.5], atol=0.02) and np.allclose(released["z_dot"], [0.5, 0.5], atol=0.1)
    assert ratio >= 100.0
    assert final.max() < E1_0 / 10.0          # and it stays down: no divergence after the best window
    # thrust saturation never hit: no thruster was asked for more than its limit (10 N, config/vehicle.yaml).
    # (saturation_count also counts rate-limited periods, e.g. after a stale controller period gave tau = 0)
    requested = max(max(abs(v) for v in m.thrust_requested) for _, m in probe.get("bridge_status") if m.thrust_requested)
    log(f"largest thrust requested {requested:.2f} N of 10 N")
    assert requested < 10.0 and bridge.link_up


def test_paper_scenario_with_sensor_noise_stays_bounded(ros_process, probe, tmp_path):
    """Noise on position, velocity, yaw and yaw rate (and 10 ms thruster lag): the error stays bounded."""
    port = free_udp_port()
    _start_loop(ros_process, port)
    start_emulator(ros_process, port, tmp_path / "emulator.jsonl", "--noise-position", "0.01",
                   "--noise-velocity", "0.02", "--noise-yaw", "0.005", "--noise-yaw-rate", "0.01",
                   "--thruster-time-constant", "0.01", "--seed", "7")
    probe.wait_for(lambda: any(m.status == 0 for _, m in probe.get("controller_status")), 30, "the first OK period")
    probe.wait_for(lambda: len(_ok_rows(probe)) and _ok_rows(probe)[-1, 0] >= 20.5, 70,
                   "20 s of control", poll=0.5)
    rows = _ok_rows(probe)
    t, e1 = rows[:, 0], rows[:, 1]
    late = e1[(t >= 10.0) & (t <= 20.0)]
    bridge = probe.get("bridge_status")[-1][1]
    log(f"with sensor noise (0.01 m, 0.02 m/s, 0.005 rad, 0.01 rad/s; 10 ms lag): ||e1|| over 10-20 s median "
        f"{np.median(late):.3e}, RMS {np.sqrt(np.mean(late ** 2)):.3e}, max {late.max():.3e} "
        f"(||e1(0)|| = {e1[0]:.3f}); theta_hat(20) = {rows[-1, 2]:.3f}; saturated periods {bridge.saturation_count}")
    assert np.all(np.isfinite(e1))
    assert late.max() < 0.2 * E1_0        # bounded: an order of magnitude below the start, no divergence
    assert rows[-1, 2] < 10.0              # theta_hat bounded


# ---------------------------------------------------------------------------------------------
def test_link_loss_goes_stale_stops_commanding_and_recovers(ros_process, probe, tmp_path):
    """Emulator killed: link_up false within telemetry_timeout (+ margin), no state, no command after it;
    a new emulator (a rebooted vehicle: its time starts again at 0): the loop recovers."""
    port = free_udp_port()
    timeout = 0.5
    _start_loop(ros_process, port, "-p", f"mavlink.telemetry_timeout:={timeout}")
    emulator = start_emulator(ros_process, port, tmp_path / "emulator1.jsonl", "--thruster-time-constant", "0")
    probe.wait_for(lambda: any(m.status == 0 for _, m in probe.get("controller_status")), 30, "the first OK period")
    time.sleep(5.0)
    last_state_before = probe.get("state")[-1][0]
    emulator.popen.kill()                       # the vehicle vanishes (no goodbye)
    killed = time.time()
    emulator.stop()
    stale = probe.wait_for(lambda: next((w for w, m in probe.get("bridge_status") if w > killed and not m.link_up),
                                        None), 5.0, "bridge_status link_up false")
    time.sleep(2.0)
    detection = stale - killed
    states_after = [w for w, _ in probe.get("state") if w > killed + timeout + 0.2]
    commands_after = [w for w, _ in probe.get("vehicle/command") if w > stale + 0.1]
    status = [m for w, m in probe.get("bridge_status") if w > stale][-1]
    log(f"link loss: last state {killed - last_state_before:.3f} s before the kill, stale reported after "
        f"{detection:.3f} s (telemetry_timeout {timeout} s); states after: {len(states_after)}, commands after: "
        f"{len(commands_after)}; detail: {status.detail!r}")
    assert detection < timeout + 0.5
    assert not states_after and not commands_after
    assert "link down" in status.detail
    # the vehicle returns (rebooted: its boot time starts again at 0, the bridge re-anchors its clock)
    returned = time.time()
    start_emulator(ros_process, port, tmp_path / "emulator2.jsonl", "--thruster-time-constant", "0")
    probe.wait_for(lambda: any(m.link_up for w, m in probe.get("bridge_status") if w > returned), 20, "link up again")
    probe.wait_for(lambda: len([w for w, _ in probe.get("state") if w > returned]) > 100, 20, "states again")
    probe.wait_for(lambda: len([m for w, m in probe.get("vehicle/command") if w > returned and m.axes[0] != 0.0]) > 50,
                   20, "non-neutral commands again")
    ok_after = [m for w, m in probe.get("controller_status") if w > returned and m.status == 0]
    log(f"recovery: link up, {len(ok_after)} OK controller periods after the vehicle returned")
    assert len(ok_after) > 50 and all(math.isfinite(v) for m in ok_after for v in m.tau)


# ---------------------------------------------------------------------------------------------
def test_never_arms_unless_told(ros_process, probe, tmp_path):
    """A disarmed vehicle stays disarmed (no COMMAND_LONG at all) with the default parameters; with
    mavlink.arm:=true the bridge sends MAV_CMD_COMPONENT_ARM_DISARM(1) and the vehicle reports armed."""
    port = free_udp_port()
    _start_loop(ros_process, port)
    record = tmp_path / "disarmed.jsonl"
    emulator = start_emulator(ros_process, port, record, "--start-disarmed")
    probe.wait_for(lambda: any(m.status == 0 for _, m in probe.get("controller_status")), 30, "control running")
    time.sleep(4.0)
    emulator.stop()
    rows = read_record(record)
    commands = [r for r in rows if r["event"] == "command_long"]
    summary = [r for r in rows if r["event"] == "summary"][-1]
    manual = summary["counts"].get("MANUAL_CONTROL", 0)
    log(f"default: {manual} MANUAL_CONTROL received by the disarmed vehicle, COMMAND_LONG: {commands}")
    assert manual > 100                       # the bridge was talking to it all along
    assert commands == [] and summary["armed"] is False
    assert not any(r.get("held") is False for r in rows if r["event"] == "state")   # never moved
    assert not any(m.armed for _, m in probe.get("bridge_status"))

    bridge = [p for p in ros_process.processes if p.name == "vehicle_bridge"][0]
    bridge.stop()
    port2 = free_udp_port()
    ros_process("affine_nh_sim", "vehicle_bridge", *bridge_args(port2, "-p", "mavlink.arm:=true")) \
        .wait_for_output("MAVLink connection opened", timeout=60)
    record2 = tmp_path / "armed.jsonl"
    since = time.time()
    emulator = start_emulator(ros_process, port2, record2, "--start-disarmed")
    probe.wait_for(lambda: any(m.armed for w, m in probe.get("bridge_status") if w > since), 20, "vehicle armed")
    emulator.stop()
    commands = [r for r in read_record(record2) if r["event"] == "command_long"]
    log(f"mavlink.arm:=true: COMMAND_LONG received {commands}")
    assert commands and all(c["command"] == 400 and c["param1"] == 1.0 for c in commands)


# ---------------------------------------------------------------------------------------------
class FakeVehicle:
    """This test process as a (badly behaved) vehicle: heartbeats, telemetry, and whatever else."""

    def __init__(self, port: int) -> None:
        import threading
        from affine_nh_sim.mavlink_link import mavlink, open_mavlink
        self.mavlink = mavlink
        self.connection = open_mavlink(f"udpout:127.0.0.1:{port}", 1, 1)
        self.t_ms = 1000
        self.commands = []               # (wall, x, r) of MANUAL_CONTROL received from the bridge
        self.lock = threading.Lock()
        self.running = True
        self.telemetry_on = True
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self) -> None:
        next_heartbeat = 0.0
        while self.running:
            now = time.monotonic()
            with self.lock:
                if now >= next_heartbeat:
                    self.connection.mav.heartbeat_send(self.mavlink.MAV_TYPE_SURFACE_BOAT,
                                                       self.mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 3)
                    next_heartbeat = now + 0.5
                if self.telemetry_on:
                    self.t_ms += 20
                    self.telemetry(self.t_ms)
                while True:
                    message = self.connection.recv_match(blocking=False)
                    if message is None:
                        break
                    if message.get_type() == "MANUAL_CONTROL":
                        self.commands.append((time.time(), message.x, message.r))
            time.sleep(0.02)

    def telemetry(self, t_ms: int, x: float = 1.0) -> None:
        mav = self.connection.mav
        mav.local_position_ned_send(t_ms & 0xFFFFFFFF, x, 2.0, 0.0, 0.3, 0.1, 0.0)
        mav.attitude_send(t_ms & 0xFFFFFFFF, 0.0, 0.0, 0.4, 0.0, 0.0, 0.05)

    def send(self, fn) -> None:
        with self.lock:
            fn(self.connection)

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=2.0)
        self.connection.close()


def _status(probe, topic="bridge_status"):
    return probe.get(topic)[-1][1]


def test_bad_mavlink_input_and_bad_commands(ros_process, probe):
    """Garbage bytes, unexpected types, other systems, NaN telemetry, time jumps; NaN and stale
    ControlInput: no crash, finite states only, rejected counted, neutral commands."""
    from affine_nh_msgs.msg import ControlInput
    port = free_udp_port()
    bridge = ros_process("affine_nh_sim", "vehicle_bridge", *bridge_args(port, "-p", "mavlink.command_timeout:=0.25"))
    bridge.wait_for_output("MAVLink connection opened", timeout=60)
    vehicle = FakeVehicle(port)
    try:
        probe.wait_for(lambda: len(probe.get("state")) > 20, 20, "states from the fake vehicle")
        probe.wait_for(lambda: len(vehicle.commands) > 10, 10, "commands at the fake vehicle")
        assert all(x == 0 and r == 0 for _, x, r in vehicle.commands), "no ControlInput yet: commands must be neutral"
        rejected_before = _status(probe).rejected_messages
        mavlink = vehicle.mavlink
        vehicle.send(lambda c: c.write(bytes(range(256)) * 4))                          # garbage
        vehicle.send(lambda c: c.write(b"\xfd\x09\x00\x00\x07\x01\x01\x21\x00\x00"))   # truncated MAVLink 2 frame
        vehicle.send(lambda c: c.mav.param_set_send(1, 1, b"ARMING_CHECK", 0.0, 9))     # unexpected types
        vehicle.send(lambda c: c.mav.mission_count_send(1, 1, 3))
        vehicle.send(lambda c: c.mav.manual_control_send(255, 1000, 0, 0, 0, 0))
        vehicle.send(lambda c: c.mav.local_position_ned_send(vehicle.t_ms + 5, float("nan"), 0, 0, 0, 0, 0))
        vehicle.send(lambda c: c.mav.attitude_send(vehicle.t_ms + 5, 0, 0, float("inf"), 0, 0, 0))
        vehicle.send(lambda c: vehicle.telemetry(vehicle.t_ms - 200))                   # out of order (200 ms back)
        other = vehicle.mavlink.MAVLink(vehicle.connection, srcSystem=42, srcComponent=1)
        vehicle.send(lambda c: other.local_position_ned_send(vehicle.t_ms, 1e6, 1e6, 0, 0, 0, 0))  # another system
        time.sleep(1.0)
        vehicle.send(lambda c: setattr(vehicle, "t_ms", vehicle.t_ms + 100_000))       # vehicle time leaps 100 s
        time.sleep(1.0)
        assert bridge.running, bridge.describe()
        status = _status(probe)
        states = probe.get("state")
        log(f"bad input: rejected {status.rejected_messages - rejected_before} (garbage, NaN, inf, out of order), "
            f"detail {status.detail!r}; {len(states)} states, link_up {status.link_up}")
        assert status.rejected_messages - rejected_before >= 4
        assert status.link_up
        for _, msg in states:
            for field in ("q", "q_dot", "z", "z_dot", "multiplier", "constraint_residual"):
                assert all(math.isfinite(v) for v in getattr(msg, field)), f"non-finite {field} published"
            assert abs(msg.q[0]) < 100.0           # nothing of system 42's 1e6 m
        assert "vehicle time jumped" in bridge.output() and "clock re-anchored" in bridge.output()
        stamps = [stamp_s(m.header.stamp) for _, m in states]
        assert all(b > a for a, b in zip(stamps, stamps[1:])), "state stamps must increase through the time jump"

        # ControlInput: NaN -> neutral and counted; valid -> thrust; stale -> neutral again
        publisher = probe.publisher("control_input", ControlInput)
        time.sleep(1.0)
        bad = ControlInput()
        bad.tau = [float("nan"), 0.0]
        rejected = _status(probe).rejected_messages
        since = time.time()
        for _ in range(10):
            publisher.publish(bad)
            time.sleep(0.02)
        time.sleep(0.3)
        assert all(x == 0 and r == 0 for w, x, r in vehicle.commands if w > since)
        assert _status(probe).rejected_messages >= rejected + 5
        assert "invalid ControlInput" in bridge.output()
        good = ControlInput()
        good.tau = [2.0, 0.3]
        since = time.time()
        for _ in range(25):
            publisher.publish(good)
            time.sleep(0.02)
        moving = [(x, r) for w, x, r in vehicle.commands if w > since + 0.1]
        stopped_at = time.time()
        time.sleep(1.0)
        after = [(x, r) for w, x, r in vehicle.commands if w > stopped_at + 0.4]
        log(f"commands for tau = [2, 0.3]: {moving[-1] if moving else None}; 0.4 s after the last ControlInput: "
            f"{after[-1] if after else None}")
        # tau = [2 N, 0.3 N m], +x starboard: X = 2 N, N = -0.3 N m; T_p = 0.5, T_s = 1.5 N of 10 N
        assert moving and moving[-1] == (100, -50)
        assert after and all(c == (0, 0) for c in after)
        # a vehicle that stops sending: stale, no commands
        vehicle.telemetry_on = False
        stopped = time.time()
        probe.wait_for(lambda: any(not m.link_up for w, m in probe.get("bridge_status") if w > stopped), 5, "stale")
        time.sleep(0.5)
        stale_at = next(w for w, m in probe.get("bridge_status") if w > stopped and not m.link_up)
        assert not [w for w, _, _ in vehicle.commands if w > stale_at + 0.1]
    finally:
        vehicle.close()


@pytest.mark.parametrize("url,expected", [("udpout:nonexistent.invalid:14651", "host 'nonexistent.invalid' does not resolve now")])
def test_url_that_cannot_be_opened(ros_process, probe, url, expected):
    """A URL that may work later (an outgoing URL whose host name does not resolve yet: DNS on a vehicle)
    is retried, and the warning is repeated while it lasts; test_impossible_url.py has the URLs that never
    can (exit 2), among them a listening URL whose host is not an address of this machine."""
    from affine_nh_msgs.msg import BridgeStatus
    probe.record("/bad/bridge_status", BridgeStatus)
    bridge = ros_process("affine_nh_sim", "vehicle_bridge", "--ros-args", "-r", "__ns:=/bad", "-p",
                         f"mavlink.url:={url}", "-p", "mavlink.reconnect_period:=0.5")
    bridge.wait_for_output(expected, timeout=60)
    probe.wait_for(lambda: probe.get("/bad/bridge_status"), 20, "bridge_status")
    time.sleep(1.5)
    status = _status(probe, "/bad/bridge_status")
    log(f"{url}: bridge_status link_up {status.link_up}, detail {status.detail!r}")
    assert bridge.running and not status.link_up and expected in status.detail
    assert "Traceback" not in bridge.output()
    assert bridge.output().count("; retrying every 0.5 s, no commands sent") == 1    # said once at once,
    bridge.wait_for_output("still no MAVLink connection: ", timeout=60)              # then every 10 s
    assert bridge.running and "Traceback" not in bridge.output()


@pytest.mark.parametrize("command_message", ["manual_control", "rc_override"])
def test_tau_reaches_the_thrusters(ros_process, probe, tmp_path, command_message):
    """ControlInput tau -> allocation -> MANUAL_CONTROL or RC_CHANNELS_OVERRIDE -> the emulator's mixer:
    the emulated vessel's thruster commands and tau are the ones the allocation predicts."""
    from affine_nh_msgs.msg import ControlInput
    port = free_udp_port()
    ros_process("affine_nh_sim", "vehicle_bridge", *bridge_args(port, "-p", f"mavlink.command_message:={command_message}")) \
        .wait_for_output("MAVLink connection opened", timeout=60)
    record = tmp_path / "emulator.jsonl"
    emulator = start_emulator(ros_process, port, record, "--thruster-time-constant", "0", "--vehicle-set",
                              "vehicle.thrust_curve=quadratic")
    probe.wait_for(lambda: probe.get("state"), 20, "states")
    publisher = probe.publisher("control_input", ControlInput)
    message = ControlInput()
    message.tau = [2.0, 0.3]
    for _ in range(75):
        publisher.publish(message)
        time.sleep(0.02)
    emulator.stop()
    rows = read_record(record)
    applied = [r for r in rows if r["event"] == "state" and not r["held"]][-10:]
    counts = [r for r in rows if r["event"] == "summary"][-1]["counts"]
    # the bridge's thrust curve defaults to linear: the emulator is told quadratic, so this also checks
    # that the vessel, not the bridge, applies its own curve: u from the linear inverse, T = 10 u |u|
    u_expected = np.array([0.5, 1.5]) / 10.0            # T_p = 0.5 N, T_s = 1.5 N (see the bad-input test)
    log(f"{command_message}: emulator received {counts}; last u {applied[-1]['u']}, tau {applied[-1]['tau']}")
    assert counts.get("MANUAL_CONTROL" if command_message == "manual_control" else "RC_CHANNELS_OVERRIDE", 0) > 30
    resolution = 1e-3 if command_message == "manual_control" else 2e-3     # int16 x, r / PWM microseconds
    np.testing.assert_allclose(applied[-1]["u"], u_expected, atol=resolution)
    thrust = 10.0 * u_expected * np.abs(u_expected)
    np.testing.assert_allclose(applied[-1]["thrust"], thrust, atol=0.05)
    assert all(r["held"] is False for r in applied)
