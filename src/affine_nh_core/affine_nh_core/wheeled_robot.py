"""Differential-drive wheeled mobile robot: the classical linear constraint A(q) = 0 (Remark 1).

q = [x, y, theta], z = [s, theta] (s the arc length travelled).  No side slip:

    x' sin th - y' cos th = 0            J^T = [sin th, -cos th, 0], A = 0
    S = [[cos th, 0], [sin th, 0], [0, 1]],  eta = 0
    M = diag(m + m0, m + m0, I + I0),  V = G = 0
    B = (1/r) [[cos th, cos th], [sin th, sin th], [R, -R]]  ("differential_drive": wheel torques,
        wheel radius r, half axle width R; S^T B = (1/r) [[1, 1], [R, -R]] is never singular)
    B = S                                                     ("heading": surge force, yaw moment)
"""
from __future__ import annotations

import math

import numpy as np

from .boat import _nonnegative, _positive
from .errors import InvalidInputError
from .model import ConstrainedModel


class WheeledMobileRobot(ConstrainedModel):
    """Unicycle-type robot with two driven wheels; the payload (m0, I0) is the uncertainty."""

    n, m, r = 3, 1, 2
    name = "wheeled_robot"
    coordinate_names = ("x", "y", "theta")
    z_names = ("s", "theta")
    input_names = ("tau_right", "tau_left")
    multiplier_names = ("lambda",)
    z_from_q = {1: 2}
    INPUT_MATRICES = ("differential_drive", "heading")

    def __init__(self, m: float = 10.0, I: float = 1.0, m0: float = 1.0, I0: float = 0.1,
                 wheel_radius: float = 0.1, axle_half_width: float = 0.25,
                 input_matrix: str = "differential_drive"):
        self.mass = _positive("m", m)
        self.inertia = _positive("I", I)
        self.m0 = _nonnegative("m0", m0)
        self.I0 = _nonnegative("I0", I0)
        self.wheel_radius = _positive("wheel_radius", wheel_radius)
        self.axle_half_width = _positive("axle_half_width", axle_half_width)
        if input_matrix not in self.INPUT_MATRICES:
            raise InvalidInputError(f"input_matrix: must be one of {self.INPUT_MATRICES}, got {input_matrix!r}")
        self.input_matrix = input_matrix
        self._heading = input_matrix == "heading"
        if self._heading:
            self.input_names = ("tau_surge", "tau_yaw")
        self._p = self.params()

    def params(self) -> dict:
        return {"mass": self.mass + self.m0, "inertia": self.inertia + self.I0}

    def M(self, q):
        mt, it = self._p["mass"], self._p["inertia"]
        return np.diag([mt, mt, it])

    def V(self, q, q_dot):
        return np.zeros((3, 3))

    def G(self, q):
        return np.zeros(3)

    def J(self, q):
        th = q[2]
        return np.array([[math.sin(th)], [-math.cos(th)], [0.0]])

    def A(self, q):
        return np.zeros(1)

    def S(self, q):
        th = q[2]
        return np.array([[math.cos(th), 0.0], [math.sin(th), 0.0], [0.0, 1.0]])

    def eta(self, q):
        return np.zeros(3)

    def S_dot(self, q, q_dot):
        th, th_dot = q[2], q_dot[2]
        return np.array([[-math.sin(th) * th_dot, 0.0], [math.cos(th) * th_dot, 0.0], [0.0, 0.0]])

    def eta_dot(self, q, q_dot):
        return np.zeros(3)

    def B(self, q):
        if self._heading:
            return self.S(q)
        th, rw, R = q[2], self.wheel_radius, self.axle_half_width
        c, s = math.cos(th), math.sin(th)
        return np.array([[c, c], [s, s], [R, -R]]) / rw

    def _b1(self):
        if self._heading:
            return 1.0, 0.0, 0.0, 1.0
        rw, R = self.wheel_radius, self.axle_half_width
        return 1.0 / rw, 1.0 / rw, R / rw, -R / rw

    def kinematics(self, q, z_dot, xp=math, p=None):
        return [xp.cos(q[2]) * z_dot[0], xp.sin(q[2]) * z_dot[0], z_dot[1]]

    def reduced_terms(self, q, q_dot, xp=math, p=None):
        p = p or self._p
        zero = 0.0 * q[2]
        b11, b12, b21, b22 = self._b1()
        M1 = [[p["mass"] + zero, zero], [zero, p["inertia"] + zero]]
        V1 = [[zero, zero], [zero, zero]]          # S^T M S' = 0
        G1 = [zero, zero]                          # eta = 0, G = 0
        B1 = [[b11 + zero, b12 + zero], [b21 + zero, b22 + zero]]
        return M1, V1, G1, B1

    def reduced_rhs(self, q, z_dot, tau, xp=math, p=None):
        p = p or self._p
        b11, b12, b21, b22 = self._b1()
        c, s = xp.cos(q[2]), xp.sin(q[2])
        q_dot = [c * z_dot[0], s * z_dot[0], z_dot[1]]
        z_ddot = [(b11 * tau[0] + b12 * tau[1]) / p["mass"], (b21 * tau[0] + b22 * tau[1]) / p["inertia"]]
        return q_dot, z_ddot

    def multiplier(self, q, z_dot, z_ddot, tau, xp=math, p=None):
        # J^T J = 1, J^T S = 0, J^T B = 0:  lambda = J^T M S' z' = -(m + m0) theta' s'  (lateral force)
        p = p or self._p
        return [-p["mass"] * z_dot[1] * z_dot[0] + 0.0 * q[2]]

    def constraint_residual(self, q, q_dot, xp=math, p=None):
        return [xp.sin(q[2]) * q_dot[0] - xp.cos(q[2]) * q_dot[1]]

    def describe(self) -> str:
        return (f"wheeled_robot(m={self.mass}, I={self.inertia}, m0={self.m0}, I0={self.I0}, "
                f"r={self.wheel_radius}, R={self.axle_half_width}, input_matrix={self.input_matrix})")
