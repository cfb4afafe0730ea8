"""Unit tests of the pymavlink plumbing (no ROS; sockets only to test opening): URLs, vehicle clock, telemetry assembly."""

import math

import pytest

from affine_nh_sim.mavlink_link import (MavlinkUrlError, TelemetryAssembler, TelemetryRejected, TimeJump,
                                        VehicleClock, check_mavlink_url, manual_from_rc_pwm, mavlink,
                                        open_mavlink, rc_override_pwm)

MAV = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


@pytest.mark.parametrize("url", ["udpin:127.0.0.1:14650", "udpout:localhost:14550", "tcp:10.0.0.2:5760",
                                 "/dev/ttyUSB0,57600", "/dev/ttyACM0"])
def test_valid_urls(url):
    assert check_mavlink_url(url) == url


@pytest.mark.parametrize("url,reason", [("", "empty"), ("udp:127.0.0.1", "expected"), ("udpin:host:0", "out of range"),
                                        ("http://x:1", "expected"), ("/dev/ttyUSB0,fast", "baud"),
                                        ("udpin:127.0.0.1:99999", "out of range")])
def test_invalid_urls_say_why(url, reason):
    with pytest.raises(MavlinkUrlError, match=reason):
        check_mavlink_url(url)


def test_a_serial_url_opens_a_terminal_device_and_refuses_another_device():
    """/dev/null and a pty were retried for ever: pyserial was not installed ('cannot open (ModuleNotFoundError
    ...)'), and /dev/null can never be a serial port (issue 10 trial 6, N-13)."""
    import os
    with pytest.raises(MavlinkUrlError, match=r"'/dev/null,57600': /dev/null is not a serial port"):
        check_mavlink_url("/dev/null,57600")
    controller, device = os.openpty()
    try:
        url = f"{os.ttyname(device)},57600"
        assert check_mavlink_url(url) == url
        connection = open_mavlink(url, 255, 190)
        connection.close()
    finally:
        os.close(controller)
        os.close(device)


def test_unopenable_urls_raise_one_error_type():
    import socket
    with pytest.raises(MavlinkUrlError, match="does not exist"):
        open_mavlink("/dev/affine_nh_no_such_port", 255, 190)
    with socket.socket() as s:          # a TCP port nobody listens on: refused (the vehicle is not there yet)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(MavlinkUrlError, match="cannot open"):
        open_mavlink(f"tcp:127.0.0.1:{port}", 255, 190)
    with pytest.raises(MavlinkUrlError, match="host 'nonexistent.invalid' does not resolve now"):
        open_mavlink("udpout:nonexistent.invalid:14550", 255, 190)   # DNS may come later: the bridge retries


@pytest.mark.parametrize("url,reason", [("udpin:192.0.2.1:14651", "'192.0.2.1' is not an address of this machine"),
                                        ("udp:nonexistent.invalid:14550", "'nonexistent.invalid' does not resolve"),
                                        ("tcpin:192.0.2.1:5760", "is not an address of this machine")])
def test_a_listening_url_needs_an_address_of_this_machine(url, reason):
    with pytest.raises(MavlinkUrlError, match=reason):
        check_mavlink_url(url)
    assert check_mavlink_url("udpin:localhost:14650") == "udpin:localhost:14650"
    assert check_mavlink_url("udpout:nonexistent.invalid:14550")     # outgoing: left to the retries


def test_vehicle_clock_filters_jitter_and_detects_jumps():
    clock = VehicleClock(max_jump=1.0)
    assert clock.stamp(10.0, 1000.05) == (pytest.approx(1000.05), False)
    stamp, jumped = clock.stamp(10.02, 1000.06)        # faster delivery: offset shrinks to it
    assert not jumped and stamp == pytest.approx(1000.06)
    stamp, _ = clock.stamp(10.04, 1000.15)             # slow delivery does not move the stamp
    assert stamp == pytest.approx(1000.08, abs=1e-4)
    with pytest.raises(TimeJump, match="back"):
        clock.stamp(10.03, 1000.16)                    # out of order
    stamp, jumped = clock.stamp(500.0, 1000.18)        # vehicle time leaps forward: re-anchored
    assert jumped and stamp == pytest.approx(1000.18)
    stamp, jumped = clock.stamp(0.5, 1000.20)          # reboot: back by far more than max_jump
    assert jumped and stamp == pytest.approx(1000.20)
    with pytest.raises(TimeJump):
        clock.stamp(float("nan"), 1000.3)


def _pair(t_ms, yaw=0.3, x=1.0):
    return (MAV.local_position_ned_encode(t_ms, x, 2.0, 0.0, 0.5, -0.5, 0.0),
            MAV.attitude_encode(t_ms, 0.0, 0.0, yaw, 0.0, 0.0, 0.1))


def test_pairs_are_emitted_once_in_either_order():
    assembler = TelemetryAssembler()
    position, attitude = _pair(1000)
    assert assembler.add(position) is None
    sample = assembler.add(attitude)
    assert (sample.t_vehicle, sample.north, sample.east, sample.yaw, sample.yaw_rate) == (1.0, 1.0, 2.0,
                                                                                          pytest.approx(0.3), pytest.approx(0.1))
    position, attitude = _pair(1020)
    assert assembler.add(attitude) is None            # attitude first this time
    assert assembler.add(position).t_vehicle == pytest.approx(1.02)
    assert assembler.add(_pair(1020)[1]) is None      # a lone repeated half is not a new sample


def test_nan_telemetry_is_rejected_by_field():
    assembler = TelemetryAssembler()
    bad = MAV.local_position_ned_encode(1000, float("nan"), 0.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(TelemetryRejected, match="LOCAL_POSITION_NED.x"):
        assembler.add(bad)


def test_odometry_with_body_velocity():
    assembler = TelemetryAssembler("auto")
    yaw = math.radians(90.0)
    odometry = MAV.odometry_encode(2_000_000, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, 1.0, 2.0, 0.0,
                                   [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)], 1.5, 0.0, 0.0, 0.0, 0.0, 0.2,
                                   [float("nan")] + [0.0] * 20, [float("nan")] + [0.0] * 20, 0, 0, 100)
    sample = assembler.add(odometry)
    assert sample.source == "odometry" and sample.t_vehicle == 2.0
    assert sample.yaw == pytest.approx(yaw)
    assert (sample.v_north, sample.v_east) == (pytest.approx(0.0, abs=1e-9), pytest.approx(1.5))  # forward = east
    assert sample.yaw_rate == pytest.approx(0.2)
    assert all(assembler.add(m) is None for m in _pair(2100))   # odometry preferred once seen


def test_rc_pwm_round_trip():
    assert rc_override_pwm(1000, -1000) == (2000, 1000)
    assert manual_from_rc_pwm(*rc_override_pwm(300, -200)) == (300.0, -200.0)


def test_a_udpin_port_another_link_holds_is_refused_not_shared():
    """pymavlink binds udpin with SO_REUSEADDR: a second bridge on the port of a running one (two runs, or a
    test, picking the same free port) bound it too, silently, and took its datagrams (issue 10 trial 2,
    item 20: 'malformed MAVLink bytes' from another user's link). The second is refused, naming the port."""
    from mavlink_helpers import free_udp_port
    port = free_udp_port()
    first = open_mavlink(f"udpin:127.0.0.1:{port}", 255, 190)          # a running bridge's link
    try:
        with pytest.raises(MavlinkUrlError, match=f"UDP port {port} is already bound by another process"):
            open_mavlink(f"udpin:127.0.0.1:{port}", 255, 190)
        peer = open_mavlink(f"udpout:127.0.0.1:{port}", 1, 1)         # its vehicle: reaches the first link
        try:
            peer.mav.heartbeat_send(10, 3, 0, 0, 0)
            got = first.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
            assert got is not None and got.get_srcSystem() == 1
        finally:
            peer.close()
    finally:
        first.close()
    again = open_mavlink(f"udpin:127.0.0.1:{port}", 255, 190)          # free once the first one closed
    again.close()
