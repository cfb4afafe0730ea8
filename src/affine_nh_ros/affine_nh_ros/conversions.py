"""Messages <-> numpy arrays, in one place for every node (plant, controller, trajectory, bridges).

Stamps are handled as integer nanoseconds so that lock-step times compare exactly. Every array
read from a message is checked for length and finiteness; a rejection raises the core's
InvalidInputError with a message that names the message and the field ("state.q[1] = nan ...").
No mathematics here: only copying, checking and stamping. StateMessages holds the messages a plant
(plant_node, the vehicle bridge) publishes, allocated once and refilled, so a period allocates none.
"""
from __future__ import annotations

import array
import math
from typing import Sequence

import numpy as np
from affine_nh_core.errors import InvalidInputError
from affine_nh_core.model import ConstrainedModel
from affine_nh_core.plant import PlantState
from affine_nh_core.reference import ReferenceSample
from affine_nh_msgs.msg import ConstrainedState
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry

NS_PER_S = 1_000_000_000


# ---------------------------------------------------------------------------------------------
# time
def stamp_to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time -> integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def ns_to_stamp(ns: int, out: Time | None = None) -> Time:
    """Integer nanoseconds -> builtin_interfaces/Time (filled into `out` when given)."""
    stamp = Time() if out is None else out
    sec, nanosec = divmod(int(ns), NS_PER_S)
    stamp.sec = sec
    stamp.nanosec = nanosec
    return stamp


def ns_to_seconds(ns: int) -> float:
    return ns / NS_PER_S


def seconds_to_ns(t: float) -> int:
    return int(round(t * NS_PER_S))


def step_time_ns(k: int, rate_hz: float) -> int:
    """Stamp of sample k of a fixed-rate clock starting at 0: round(k / rate) in nanoseconds."""
    return int(round(k * NS_PER_S / rate_hz))


def step_index(ns: int, rate_hz: float) -> int:
    """The sample index k whose stamp is `ns` on a fixed-rate clock (inverse of step_time_ns)."""
    return int(round(ns * rate_hz / NS_PER_S))


# ---------------------------------------------------------------------------------------------
# arrays
def to_msg_array(values) -> array.array:
    """A float64 array for a float64[] field (the generated setters take array.array without a per-element check)."""
    return array.array("d", np.ascontiguousarray(values, dtype=np.float64).tobytes())


def field_array(msg, field: str, length: int | Sequence[int], where: str) -> np.ndarray:
    """Copy of the float64[] `field` of `msg` as a numpy array, checked for length and finiteness.

    `length` is the required length, or a tuple of accepted lengths (e.g. (0, m) for an optional field).
    Raises InvalidInputError naming `where.field` and the offending value.
    """
    values = np.array(getattr(msg, field), dtype=np.float64)
    lengths = (length,) if isinstance(length, int) else tuple(length)
    if values.ndim != 1 or values.size not in lengths:
        expected = " or ".join(str(n) for n in lengths)
        raise InvalidInputError(f"{where}.{field}: expected {expected} values, got {values.size}")
    return _require_finite(values, f"{where}.{field}")


def check_finite_vector(values, name: str, length: int) -> np.ndarray:
    """A numpy vector of `length` finite floats, or InvalidInputError naming `name`."""
    vec = np.asarray(values, dtype=np.float64)
    if vec.shape != (length,):
        raise InvalidInputError(f"{name}: expected {length} values, got shape {vec.shape}")
    return _require_finite(vec, name)


def _require_finite(values: np.ndarray, name: str) -> np.ndarray:
    """`values`, or InvalidInputError naming the first non-finite component ("state.q[1] = nan ...")."""
    finite = np.isfinite(values)
    if not finite.all():
        i = int(np.argmin(finite))
        raise InvalidInputError(f"{name}[{i}] = {float(values[i])!r} is not finite")
    return values


# ---------------------------------------------------------------------------------------------
# ConstrainedState
def state_from_msg(msg, model: ConstrainedModel) -> tuple[int, PlantState]:
    """ConstrainedState -> (stamp in ns, PlantState with t = stamp in s). Raises InvalidInputError."""
    n, m = model.n, model.m
    k = n - m
    if msg.system and msg.system != model.name:
        raise InvalidInputError(f"state.system: {msg.system!r}, but this node's model is {model.name!r}")
    stamp_ns = stamp_to_ns(msg.header.stamp)
    state = PlantState(
        t=ns_to_seconds(stamp_ns),
        q=field_array(msg, "q", n, "state"),
        q_dot=field_array(msg, "q_dot", n, "state"),
        z=field_array(msg, "z", k, "state"),
        z_dot=field_array(msg, "z_dot", k, "state"),
        multiplier=field_array(msg, "multiplier", m, "state"),
        constraint_residual=field_array(msg, "constraint_residual", (0, m), "state"),
    )
    return stamp_ns, state


def fill_state_msg(msg: ConstrainedState, state: PlantState, stamp_ns: int, frame_id: str, system: str,
                   multiplier_is_estimate: bool = False) -> ConstrainedState:
    """Write a PlantState into a ConstrainedState stamped `stamp_ns` (the time the state refers to)."""
    ns_to_stamp(stamp_ns, msg.header.stamp)
    msg.header.frame_id = frame_id
    msg.system = system
    msg.q = to_msg_array(state.q)
    msg.q_dot = to_msg_array(state.q_dot)
    msg.z = to_msg_array(state.z)
    msg.z_dot = to_msg_array(state.z_dot)
    msg.multiplier = to_msg_array(state.multiplier)
    msg.constraint_residual = to_msg_array(state.constraint_residual)
    msg.multiplier_is_estimate = bool(multiplier_is_estimate)
    return msg


# ---------------------------------------------------------------------------------------------
# Reference
def reference_from_msg(msg, model: ConstrainedModel) -> tuple[int, ReferenceSample]:
    """Reference -> (stamp in ns, ReferenceSample). Raises InvalidInputError naming the field."""
    k, m = model.n - model.m, model.m
    field_array(msg, "q_d", (0, model.n), "reference")   # optional, only checked
    sample = ReferenceSample(
        z_d=field_array(msg, "z_d", k, "reference"),
        z_d_dot=field_array(msg, "z_d_dot", k, "reference"),
        z_d_ddot=field_array(msg, "z_d_ddot", k, "reference"),
        z_d_dddot=field_array(msg, "z_d_dddot", k, "reference"),
        multiplier_d=field_array(msg, "multiplier_d", m, "reference"),
    )
    return stamp_to_ns(msg.header.stamp), sample


def fill_reference_msg(msg, sample: ReferenceSample, stamp_ns: int, frame_id: str, q_d=None):
    """Write a ReferenceSample (and optionally q_d) into a Reference message."""
    ns_to_stamp(stamp_ns, msg.header.stamp)
    msg.header.frame_id = frame_id
    msg.z_d = to_msg_array(sample.z_d)
    msg.z_d_dot = to_msg_array(sample.z_d_dot)
    msg.z_d_ddot = to_msg_array(sample.z_d_ddot)
    msg.z_d_dddot = to_msg_array(sample.z_d_dddot)
    msg.multiplier_d = to_msg_array(np.atleast_1d(sample.multiplier_d))
    msg.q_d = to_msg_array(() if q_d is None else q_d)
    return msg


# ---------------------------------------------------------------------------------------------
# ControlInput
def tau_from_msg(msg, r: int) -> tuple[int, np.ndarray]:
    """ControlInput -> (state_stamp in ns, tau). Raises InvalidInputError naming the field."""
    return stamp_to_ns(msg.state_stamp), field_array(msg, "tau", r, "control_input")


def fill_control_input_msg(msg, tau, stamp_ns: int, state_stamp_ns: int, sequence: int):
    ns_to_stamp(stamp_ns, msg.header.stamp)
    msg.tau = to_msg_array(tau)
    ns_to_stamp(state_stamp_ns, msg.state_stamp)
    msg.sequence = int(sequence)
    return msg


# ---------------------------------------------------------------------------------------------
# planar pose (for PoseStamped, Odometry, nav_msgs/Path)
HEADING_NAMES = ("theta", "psi", "yaw", "phi")


def planar_pose_indices(model: ConstrainedModel) -> tuple[int, int, int | None]:
    """Indices in q of the world x, y position and of the heading, from model.coordinate_names.

    The world frame is right-handed with z up; the heading is measured from +x towards +y.
    For the boat (q = [y, x, theta]) this gives (1, 0, 2); for the wheeled robot (0, 1, 2).
    """
    names = tuple(model.coordinate_names)
    pose = getattr(model, "pose_coordinates", None)  # a system file's pose entry
    if pose:
        return names.index(pose[0]), names.index(pose[1]), (names.index(pose[2]) if pose[2] else None)
    if "x" not in names or "y" not in names:
        raise InvalidInputError(
            f"model {model.name}: coordinate_names {names} have no 'x' and 'y' to publish a pose from "
            "(a system file names them with pose: {x: ..., y: ..., heading: ...})")
    heading = next((names.index(h) for h in HEADING_NAMES if h in names), None)
    return names.index("x"), names.index("y"), heading


def yaw_to_quaternion(yaw: float, out) -> None:
    """Fill a geometry_msgs/Quaternion with a rotation of `yaw` rad about +z."""
    out.x = 0.0
    out.y = 0.0
    out.z = math.sin(0.5 * yaw)
    out.w = math.cos(0.5 * yaw)


# ---------------------------------------------------------------------------------------------
# the messages of a plant: ConstrainedState, and for standard tools PoseStamped and Odometry
class StateMessages:
    """The three messages of a plant, preallocated for one model and refilled each period.

    World frame `frame_id` (right-handed, z up; the model's x, y coordinates and heading, see
    planar_pose_indices); Odometry twist in `child_frame_id`
    (the body frame: surge along the heading, sway to its left, yaw rate).
    """

    def __init__(self, model: ConstrainedModel, frame_id: str = "world", child_frame_id: str = "base_link"):
        self.model = model
        self.frame_id = frame_id
        self.child_frame_id = child_frame_id
        self.ix, self.iy, self.iheading = planar_pose_indices(model)
        self.state = ConstrainedState()
        self.pose = PoseStamped()
        self.pose.header.frame_id = frame_id
        self.odom = Odometry()
        self.odom.header.frame_id = frame_id
        self.odom.child_frame_id = child_frame_id

    def fill_state(self, state: PlantState, stamp_ns: int, multiplier_is_estimate: bool = False) -> ConstrainedState:
        return fill_state_msg(self.state, state, stamp_ns, self.frame_id, self.model.name, multiplier_is_estimate)

    def _yaw(self, q) -> float:
        return float(q[self.iheading]) if self.iheading is not None else 0.0

    def fill_pose(self, q: np.ndarray, stamp_ns: int) -> PoseStamped:
        ns_to_stamp(stamp_ns, self.pose.header.stamp)
        position = self.pose.pose.position
        position.x, position.y, position.z = float(q[self.ix]), float(q[self.iy]), 0.0
        yaw_to_quaternion(self._yaw(q), self.pose.pose.orientation)
        return self.pose

    def fill_odometry(self, q: np.ndarray, q_dot: np.ndarray, stamp_ns: int) -> Odometry:
        ns_to_stamp(stamp_ns, self.odom.header.stamp)
        pose = self.odom.pose.pose
        pose.position.x, pose.position.y, pose.position.z = float(q[self.ix]), float(q[self.iy]), 0.0
        yaw = self._yaw(q)
        yaw_to_quaternion(yaw, pose.orientation)
        # world-frame velocity expressed in the body frame (rotation by -yaw about z)
        vx, vy = float(q_dot[self.ix]), float(q_dot[self.iy])
        c, s = math.cos(yaw), math.sin(yaw)
        twist = self.odom.twist.twist
        twist.linear.x = c * vx + s * vy
        twist.linear.y = -s * vx + c * vy
        twist.linear.z = 0.0
        twist.angular.z = float(q_dot[self.iheading]) if self.iheading is not None else 0.0
        return self.odom
