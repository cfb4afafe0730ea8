"""MAVLink plumbing shared by the vehicle bridge and the vehicle emulator (pymavlink, no ROS).

URL checking and opening, the vehicle clock (vehicle boot time -> local time, time jumps), the
assembly of telemetry messages into one vehicle sample, and the command encoders. The bridge
logic that uses them is in `mavlink_bridge.py`; the ROS node only moves its results to topics.
"""

from __future__ import annotations

import errno
import math
import os
import re
import socket
from dataclasses import dataclass
from typing import Optional

from affine_nh_core import schema

os.environ.setdefault("MAVLINK20", "1")   # ODOMETRY and MANUAL_CONTROL extensions need MAVLink 2
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

UINT16_MAX = 65535
RC_STEERING_CHANNEL = 1     # ArduPilot Rover default RCMAP_ROLL
RC_THROTTLE_CHANNEL = 3     # ArduPilot Rover default RCMAP_THROTTLE
RC_PWM_NEUTRAL = 1500
RC_PWM_HALF_RANGE = 500


class MavlinkUrlError(ValueError):
    """A MAVLink URL that is malformed or cannot be opened (message names the URL and why)."""


_SCHEMES = ("udpin", "udpout", "udp", "tcp", "tcpin")
_NET = re.compile(r"^(udpin|udpout|udp|tcp|tcpin):(.*):([^:]*)$")
_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")
#: schemes that listen on a local address (the others send to a remote one)
_LISTENING = ("udpin", "udp", "tcpin")


def check_mavlink_url(url: str) -> str:
    """Validate a MAVLink URL that could ever work: udpin:/udpout:/udp:/tcp:/tcpin:HOST:PORT (HOST an IPv4
    address or a host name, PORT 1..65535), or a serial device /dev/...[,BAUD].

    Only what no retry can fix is rejected (syntax, scheme, port, host syntax, and for a listening URL
    a host that is not an address of this machine); an outgoing URL's host that does not resolve yet
    or a device not plugged in are left to the connection, which retries (docs/vehicle-bridge.md).
    Returns the URL; raises MavlinkUrlError naming the URL and the reason.
    """
    if not isinstance(url, str) or not url.strip():
        raise MavlinkUrlError(f"MAVLink URL {url!r}: empty")
    url = url.strip()
    match = _NET.match(url)
    if match:
        scheme, host, port_text = match.groups()
        if not port_text.isdigit():
            raise MavlinkUrlError(f"MAVLink URL {url!r}: port {port_text!r} is not a number")
        port = int(port_text)
        if not 1 <= port <= 65535:
            raise MavlinkUrlError(f"MAVLink URL {url!r}: port {port} out of range 1..65535")
        _check_host(url, scheme, host)
        if scheme in _LISTENING:
            _check_local_host(url, scheme, host)
        return url
    if url.startswith("/dev/"):
        device, _, baud = url.partition(",")
        if baud and not baud.isdigit():
            raise MavlinkUrlError(f"MAVLink URL {url!r}: baud rate {baud!r} is not a number")
        if baud and int(baud) == 0:
            raise MavlinkUrlError(f"MAVLink URL {url!r}: baud rate 0")
        _check_serial_device(url, device)
        return url
    scheme = url.split(":", 1)[0] if ":" in url else ""
    if scheme in _SCHEMES:
        raise MavlinkUrlError(f"MAVLink URL {url!r}: expected {scheme}:HOST:PORT")
    what = f"unknown scheme {scheme!r}: " if scheme and not scheme.startswith("/") else ""
    raise MavlinkUrlError(
        f"MAVLink URL {url!r}: {what}expected udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT, "
        f"tcp:HOST:PORT, tcpin:HOST:PORT or a serial device /dev/...[,BAUD]")


def _check_serial_device(url: str, device: str) -> None:
    """A device that exists must be a terminal (a serial port, a pty): /dev/null or a disk never will be.
    One that does not exist yet (a USB adapter not plugged in) or cannot be opened now is left to the retries."""
    try:
        fd = os.open(device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError:
        return
    try:
        if not os.isatty(fd):
            raise MavlinkUrlError(f"MAVLink URL {url!r}: {device} is not a serial port (not a terminal device)")
    finally:
        os.close(fd)


def _check_host(url: str, scheme: str, host: str) -> None:
    """HOST: a dotted-quad IPv4 address or a host name of DNS syntax (RFC 1123); a sending URL needs a
    destination (not 0.0.0.0)."""
    if not host:
        raise MavlinkUrlError(f"MAVLink URL {url!r}: no host (e.g. {scheme}:127.0.0.1:PORT)")
    parts = host.split(".")
    if all(p.isdigit() for p in parts):
        if len(parts) != 4 or any(int(p) > 255 or (len(p) > 1 and p[0] == "0") for p in parts):
            raise MavlinkUrlError(f"MAVLink URL {url!r}: host {host!r} is not an IPv4 address (a.b.c.d, each 0..255)")
        if host == "0.0.0.0" and scheme not in _LISTENING:
            raise MavlinkUrlError(f"MAVLink URL {url!r}: 0.0.0.0 is not a destination; {scheme} sends to a host "
                                  f"(to listen on every interface use udpin:0.0.0.0:PORT)")
        return
    if len(host) > 253 or not all(_LABEL.match(p) for p in parts) or parts[-1].isdigit():
        raise MavlinkUrlError(f"MAVLink URL {url!r}: host {host!r} is neither an IPv4 address nor a valid host name")


def _check_local_host(url: str, scheme: str, host: str) -> None:
    """A listening URL binds HOST: it must resolve to an address of this machine (0.0.0.0: every one)."""
    hint = f"{scheme} listens on an address of this machine (every interface: {scheme}:0.0.0.0:PORT)"
    try:
        addresses = sorted({info[4][0] for info in socket.getaddrinfo(host, None, socket.AF_INET)})
    except socket.gaierror as exc:
        raise MavlinkUrlError(f"MAVLink URL {url!r}: host {host!r} does not resolve ({exc.strerror}); {hint}") from None
    for address in addresses:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            try:
                probe.bind((address, 0))
                return
            except OSError as exc:
                if exc.errno != errno.EADDRNOTAVAIL:
                    return          # another problem (a permission): the connection reports it
    named = f" ({', '.join(addresses)})" if addresses != [host] else ""
    raise MavlinkUrlError(f"MAVLink URL {url!r}: host {host!r}{named} is not an address of this machine; {hint}")


def _check_resolves(url: str) -> None:
    """An outgoing URL's host name must resolve before opening (pymavlink's udpout would drop every packet
    silently); a name that does not resolve now may later (DNS on a vehicle), so the caller retries."""
    match = _NET.match(url)
    if not match or match.group(1) in _LISTENING:
        return
    try:
        socket.getaddrinfo(match.group(2), None, socket.AF_INET)
    except socket.gaierror as exc:
        raise MavlinkUrlError(f"MAVLink URL {url!r}: host {match.group(2)!r} does not resolve now "
                              f"({exc.strerror})") from None


def _check_udp_port_free(url: str) -> None:
    """A udpin URL's port must not be bound by another socket: pymavlink binds with SO_REUSEADDR, so a second
    link on the same port (another run's bridge) would share it silently and take the first one's datagrams.
    A bind without SO_REUSEADDR fails while any other socket holds the port."""
    match = _NET.match(url)
    if not match or match.group(1) not in ("udpin", "udp"):
        return
    port = int(match.group(3))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind((match.group(2), port))
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise MavlinkUrlError(f"MAVLink URL {url!r}: UDP port {port} is already bound by another process "
                                      "(another run's bridge?); two links on one port take each other's "
                                      "datagrams: choose another port") from None


def open_mavlink(url: str, source_system: int, source_component: int):
    """Open a pymavlink connection; raises MavlinkUrlError (never another exception type)."""
    url = check_mavlink_url(url)
    _check_resolves(url)
    _check_udp_port_free(url)
    kwargs = dict(source_system=source_system, source_component=source_component, robust_parsing=True)
    try:
        if url.startswith("/dev/"):
            device, _, baud = url.partition(",")
            if not os.path.exists(device):
                raise MavlinkUrlError(f"MAVLink URL {url!r}: serial device {device} does not exist")
            connection = mavutil.mavlink_connection(device, baud=int(baud or 57600), **kwargs)
        elif url.startswith("tcp:"):
            # pymavlink retries a refused TCP connection with sleeps; one quick attempt is enough
            connection = mavutil.mavlink_connection(url, retries=0, **kwargs)
        else:
            connection = mavutil.mavlink_connection(url, **kwargs)
    except MavlinkUrlError:
        raise
    except Exception as exc:  # socket, serial and pymavlink errors all mean "cannot open"
        raise MavlinkUrlError(f"MAVLink URL {url!r}: cannot open ({type(exc).__name__}: {exc})") from exc
    return connection


# --------------------------------------------------------------------------------------------
# Vehicle time
# --------------------------------------------------------------------------------------------

class TimeJump(Exception):
    """A telemetry sample whose vehicle time is inconsistent with the previous ones."""


class VehicleClock:
    """Vehicle time (boot time, s) -> local time: local = t_vehicle + offset.

    offset is the smallest observed (receive time - vehicle time), i.e. the vehicle's time
    shifted by the fastest delivery seen, so jitter does not enter the stamps; it may grow by
    `drift` s/s (clock rate mismatch). The constant part of the link latency is not observable
    and stays in the stamps (docs/vehicle-bridge.md).

    A sample going back in time by less than `max_jump` is out of order (rejected: TimeJump);
    a jump back or forward by more than `max_jump` relative to local time (a reboot, a
    clock reset) re-anchors the clock and is reported (`jumped` True).
    """

    def __init__(self, max_jump: float = 1.0, drift: float = 1e-4) -> None:
        self.max_jump = float(max_jump)
        self.drift = float(drift)
        self.reset()

    def reset(self) -> None:
        self.offset: Optional[float] = None
        self.last_vehicle: Optional[float] = None
        self.last_local: Optional[float] = None

    def stamp(self, t_vehicle: float, t_receive: float) -> tuple[float, bool]:
        """(local stamp, jumped) for a sample; raises TimeJump for an out-of-order sample."""
        if not math.isfinite(t_vehicle):
            raise TimeJump(f"vehicle time {t_vehicle} is not finite")
        jumped = False
        if self.offset is None:
            self.offset = t_receive - t_vehicle
        else:
            d_vehicle = t_vehicle - self.last_vehicle
            d_local = t_receive - self.last_local
            if d_vehicle < 0.0 and -d_vehicle < self.max_jump:
                raise TimeJump(f"vehicle time went back by {-d_vehicle:.3f} s (out-of-order sample dropped)")
            if d_vehicle < 0.0 or d_vehicle - d_local > self.max_jump:
                jumped = True
                self.offset = t_receive - t_vehicle
            else:
                self.offset = min(self.offset + self.drift * max(d_local, 0.0), t_receive - t_vehicle)
        self.last_vehicle = t_vehicle
        self.last_local = t_receive
        return t_vehicle + self.offset, jumped


# --------------------------------------------------------------------------------------------
# Telemetry assembly
# --------------------------------------------------------------------------------------------

class TelemetryRejected(Exception):
    """A telemetry message with non-finite or out-of-range content (message says which field)."""


@dataclass
class VehicleSample:
    """One time-consistent sample of the vehicle in the local NED frame (SI units)."""
    t_vehicle: float            # s since vehicle boot
    north: float
    east: float
    down: float
    yaw: float                  # rad from north, clockwise positive
    v_north: float
    v_east: float
    v_down: float
    yaw_rate: float             # rad/s, d(yaw)/dt
    roll: float = 0.0
    pitch: float = 0.0
    source: str = "local_position+attitude"


def _check_finite(message, fields) -> None:
    for name in fields:
        value = getattr(message, name)
        values = value if isinstance(value, (list, tuple)) else [value]
        for item in values:
            if not math.isfinite(float(item)):
                raise TelemetryRejected(f"{message.get_type()}.{name} = {value} is not finite")


def yaw_from_quaternion(w: float, x: float, y: float, z: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def rotate_body_to_ned(w: float, x: float, y: float, z: float, v) -> tuple[float, float, float]:
    """Rotate a body-frame (FRD) vector into NED with the attitude quaternion [w, x, y, z]."""
    vx, vy, vz = v
    r00 = 1 - 2 * (y * y + z * z); r01 = 2 * (x * y - w * z); r02 = 2 * (x * z + w * y)
    r10 = 2 * (x * y + w * z); r11 = 1 - 2 * (x * x + z * z); r12 = 2 * (y * z - w * x)
    r20 = 2 * (x * z - w * y); r21 = 2 * (y * z + w * x); r22 = 1 - 2 * (x * x + y * y)
    return (r00 * vx + r01 * vy + r02 * vz, r10 * vx + r11 * vy + r12 * vz, r20 * vx + r21 * vy + r22 * vz)


class TelemetryAssembler:
    """LOCAL_POSITION_NED + ATTITUDE (paired by time) or ODOMETRY -> VehicleSample.

    source "auto" uses ODOMETRY once the vehicle sends it and the pair otherwise;
    "local_position" and "odometry" force one. A pair is emitted when both halves are newer
    than the last emitted sample and their times differ by at most `max_skew` s.
    """

    TELEMETRY_TYPES = ("LOCAL_POSITION_NED", "ATTITUDE", "ODOMETRY")
    SOURCES = schema.choices("mavlink.telemetry_source")

    def __init__(self, source: str = "auto", max_skew: float = 0.03) -> None:
        schema.check("mavlink.telemetry_source", source)
        self.source = source
        self.max_skew = float(max_skew)
        self.reset()

    def reset(self) -> None:
        self.position = None
        self.attitude = None
        self.last_emitted: Optional[float] = None
        self.odometry_seen = False

    def add(self, message) -> Optional[VehicleSample]:
        kind = message.get_type()
        if kind == "ODOMETRY":
            self.odometry_seen = True
            if self.source == "local_position":
                return None
            return self._odometry(message)
        if kind not in ("LOCAL_POSITION_NED", "ATTITUDE"):
            return None
        if self.source == "odometry" or (self.source == "auto" and self.odometry_seen):
            return None
        if kind == "LOCAL_POSITION_NED":
            _check_finite(message, ("x", "y", "z", "vx", "vy", "vz"))
            self.position = (message.time_boot_ms * 1e-3, message)
        else:
            _check_finite(message, ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"))
            self.attitude = (message.time_boot_ms * 1e-3, message)
        if self.position is None or self.attitude is None:
            return None
        (t_pos, pos), (t_att, att) = self.position, self.attitude
        if abs(t_pos - t_att) > self.max_skew:
            # the older half can never pair with anything newer: drop it
            if t_pos < t_att:
                self.position = None
            else:
                self.attitude = None
            return None
        self.position = self.attitude = None      # each half is used once
        t = max(t_pos, t_att)
        self.last_emitted = t
        return VehicleSample(t, pos.x, pos.y, pos.z, att.yaw, pos.vx, pos.vy, pos.vz, att.yawspeed,
                             att.roll, att.pitch, "local_position+attitude")

    def _odometry(self, message) -> VehicleSample:
        _check_finite(message, ("x", "y", "z", "q", "vx", "vy", "vz", "rollspeed", "pitchspeed", "yawspeed"))
        if message.frame_id not in (mavlink.MAV_FRAME_LOCAL_NED,):
            raise TelemetryRejected(f"ODOMETRY.frame_id = {message.frame_id}: only MAV_FRAME_LOCAL_NED (1) is supported")
        w, x, y, z = message.q
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        if not 0.5 < norm < 1.5:
            raise TelemetryRejected(f"ODOMETRY.q = {list(message.q)} is not a unit quaternion")
        w, x, y, z = w / norm, x / norm, y / norm, z / norm
        velocity = (message.vx, message.vy, message.vz)
        if message.child_frame_id == mavlink.MAV_FRAME_BODY_FRD:
            velocity = rotate_body_to_ned(w, x, y, z, velocity)
        elif message.child_frame_id != mavlink.MAV_FRAME_LOCAL_NED:
            raise TelemetryRejected(f"ODOMETRY.child_frame_id = {message.child_frame_id}: expected "
                                    f"MAV_FRAME_BODY_FRD (12) or MAV_FRAME_LOCAL_NED (1)")
        roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
        # body yaw rate -> d(yaw)/dt (ZYX Euler rates); equal to yawspeed on an even keel
        yaw_rate = (message.pitchspeed * math.sin(roll) + message.yawspeed * math.cos(roll)) / max(math.cos(pitch), 1e-6)
        t = message.time_usec * 1e-6
        self.last_emitted = t
        return VehicleSample(t, message.x, message.y, message.z, yaw_from_quaternion(w, x, y, z),
                             velocity[0], velocity[1], velocity[2], yaw_rate, roll, pitch, "odometry")


# --------------------------------------------------------------------------------------------
# Command encoders / decoders
# --------------------------------------------------------------------------------------------

def rc_override_pwm(x: int, r: int) -> tuple[int, int]:
    """MANUAL_CONTROL-style (x, r) in -1000..1000 -> (throttle PWM, steering PWM) in 1000..2000."""
    throttle = RC_PWM_NEUTRAL + int(round(RC_PWM_HALF_RANGE * x / 1000.0))
    steering = RC_PWM_NEUTRAL + int(round(RC_PWM_HALF_RANGE * r / 1000.0))
    return throttle, steering


def manual_from_rc_pwm(throttle: int, steering: int) -> tuple[float, float]:
    """Inverse of rc_override_pwm (the emulator's RC input)."""
    return (1000.0 * (throttle - RC_PWM_NEUTRAL) / RC_PWM_HALF_RANGE,
            1000.0 * (steering - RC_PWM_NEUTRAL) / RC_PWM_HALF_RANGE)


def rc_override_channels(throttle: int, steering: int) -> list[int]:
    """The 18 channel values of RC_CHANNELS_OVERRIDE: steering and throttle set, others ignored."""
    channels = [UINT16_MAX] * 18
    channels[RC_STEERING_CHANNEL - 1] = steering
    channels[RC_THROTTLE_CHANNEL - 1] = throttle
    return channels
