"""Building the messages that a plant (or whatever stands in its place) publishes.

ConstrainedState from a PlantState (or from q, q', z, z', lambda of a real vehicle), and for
standard tools the planar pose as geometry_msgs/PoseStamped and the motion as nav_msgs/Odometry.
The messages are allocated once and refilled, so publishing costs no allocation per period.
Shared by plant_node and the vehicle bridge.
"""
from __future__ import annotations

import math

import numpy as np
from .conversions import ns_to_stamp, planar_pose_indices, to_msg_array, yaw_to_quaternion
from affine_nh_core.model import ConstrainedModel
from affine_nh_core.plant import PlantState
from affine_nh_msgs.msg import ConstrainedState
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry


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


class StateMessages:
    """The three messages of a plant, preallocated for one model and refilled each period.

    World frame `frame_id` (right-handed, z up; the model's x, y coordinates and heading, see
    affine_nh_controller.conversions.planar_pose_indices); Odometry twist in `child_frame_id`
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
