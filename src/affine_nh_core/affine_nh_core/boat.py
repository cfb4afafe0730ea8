"""The boat on a running river of Section 4 (one class), with selectable stream profiles.

q = [y, x, theta] (y downstream, x across the river, theta heading), z = [s, theta] with s the
distance travelled through the water.  One affine constraint (no side slip relative to the water):

    cos(theta) y' - sin(theta) x' = C(x) cos(theta)      J^T = [cos th, -sin th, 0], A = C(x) cos th
    S = [[sin th, 0], [cos th, 0], [0, 1]],  eta = [C(x), 0, 0]      (the paper's eta = [x, 0, 0]: C(x) = x)
    M = diag(m + m0, m + m0, I + I0),  V = G = 0
    B = [[cos th, 0], [sin th, 0], [0, 1]]   ("paper": S^T B = diag(sin 2th, 1), singular at th = 0, pi/2)
    B = S                                    ("heading": thrust along the heading, S^T B = I)
"""
from __future__ import annotations

import math

import numpy as np

from .errors import InvalidInputError
from .model import ConstrainedModel


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise InvalidInputError(f"{name}: must be finite and > 0, got {value!r}")
    return v


def _nonnegative(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise InvalidInputError(f"{name}: must be finite and >= 0, got {value!r}")
    return v


class LinearStream:
    """C(x) = c x (the paper: c = 1 /s)."""

    def __init__(self, c: float = 1.0):
        self.c = float(c)
        if not math.isfinite(self.c):
            raise InvalidInputError(f"stream c: must be finite, got {c!r}")

    def value_slope(self, x, xp=math):
        """(C(x), C'(x)); x a float (xp=math) or an array (xp=numpy)."""
        return self.c * x, self.c + 0.0 * x

    def __call__(self, x: float) -> float:
        return self.c * x

    def __repr__(self) -> str:
        return f"LinearStream(c={self.c})"


class UniformStream:
    """C(x) = c everywhere (m/s)."""

    def __init__(self, c: float = 1.0):
        self.c = float(c)
        if not math.isfinite(self.c):
            raise InvalidInputError(f"stream c: must be finite, got {c!r}")

    def value_slope(self, x, xp=math):
        return self.c + 0.0 * x, 0.0 * x

    def __call__(self, x: float) -> float:
        return self.c

    def __repr__(self) -> str:
        return f"UniformStream(c={self.c})"


class ParabolicStream:
    """A river of width w between banks x = 0 and x = w: C(x) = 4 c_max x (w - x) / w^2 inside,
    peak c_max at mid-river, and C(x) = 0 outside [0, w] (still water beyond the banks; the model
    has no bank contact, so a boat that leaves the river just stops feeling the stream)."""

    def __init__(self, c_max: float = 1.0, width: float = 10.0):
        self.c_max = float(c_max)
        if not math.isfinite(self.c_max):
            raise InvalidInputError(f"stream c_max: must be finite, got {c_max!r}")
        self.width = _positive("stream width", width)

    def value_slope(self, x, xp=math):
        w, c = self.width, self.c_max
        if xp is math:
            if 0.0 <= x <= w:
                return 4.0 * c * x * (w - x) / (w * w), 4.0 * c * (w - 2.0 * x) / (w * w)
            return 0.0, 0.0
        inside = (x >= 0.0) & (x <= w)
        return (np.where(inside, 4.0 * c * x * (w - x) / (w * w), 0.0),
                np.where(inside, 4.0 * c * (w - 2.0 * x) / (w * w), 0.0))

    def __call__(self, x: float) -> float:
        return self.value_slope(x)[0]

    def __repr__(self) -> str:
        return f"ParabolicStream(c_max={self.c_max}, width={self.width})"


class BoatOnRiver(ConstrainedModel):
    """Boat (mass m, inertia I) with unknown payload (m0, I0) on a river with stream C(x), Section 4."""

    n, m, r = 3, 1, 2
    name = "boat_on_river"
    coordinate_names = ("y", "x", "theta")
    z_names = ("s", "theta")
    input_names = ("tau_surge", "tau_yaw")
    multiplier_names = ("lambda",)
    z_from_q = {1: 2}
    INPUT_MATRICES = ("paper", "heading")

    def __init__(self, m: float = 1.0, I: float = 1.0, m0: float = 0.1, I0: float = 0.1,
                 stream=None, input_matrix: str = "paper"):
        self.mass = _positive("m", m)
        self.inertia = _positive("I", I)
        self.m0 = _nonnegative("m0", m0)
        self.I0 = _nonnegative("I0", I0)
        self.stream = stream if stream is not None else LinearStream(1.0)
        if input_matrix not in self.INPUT_MATRICES:
            raise InvalidInputError(f"input_matrix: must be one of {self.INPUT_MATRICES}, got {input_matrix!r}")
        self.input_matrix = input_matrix
        self._heading = input_matrix == "heading"
        self._p = self.params()

    def params(self) -> dict:
        return {"mass": self.mass + self.m0, "inertia": self.inertia + self.I0}

    # ---- matrices ---------------------------------------------------------------------------
    def M(self, q):
        mt, it = self._p["mass"], self._p["inertia"]
        return np.diag([mt, mt, it])

    def V(self, q, q_dot):
        return np.zeros((3, 3))

    def G(self, q):
        return np.zeros(3)

    def J(self, q):
        th = q[2]
        return np.array([[math.cos(th)], [-math.sin(th)], [0.0]])

    def A(self, q):
        return np.array([self.stream(q[1]) * math.cos(q[2])])

    def S(self, q):
        th = q[2]
        return np.array([[math.sin(th), 0.0], [math.cos(th), 0.0], [0.0, 1.0]])

    def eta(self, q):
        return np.array([self.stream(q[1]), 0.0, 0.0])

    def S_dot(self, q, q_dot):
        th, th_dot = q[2], q_dot[2]
        return np.array([[math.cos(th) * th_dot, 0.0], [-math.sin(th) * th_dot, 0.0], [0.0, 0.0]])

    def eta_dot(self, q, q_dot):
        return np.array([self.stream.value_slope(q[1])[1] * q_dot[1], 0.0, 0.0])

    def B(self, q):
        th = q[2]
        if self._heading:
            return self.S(q)
        return np.array([[math.cos(th), 0.0], [math.sin(th), 0.0], [0.0, 1.0]])

    # ---- closed forms (floats with xp=math, arrays with xp=numpy) -----------------------------
    def kinematics(self, q, z_dot, xp=math, p=None):
        s, c = xp.sin(q[2]), xp.cos(q[2])
        C = self.stream.value_slope(q[1], xp)[0]
        return [s * z_dot[0] + C, c * z_dot[0], z_dot[1]]  # eq. (28)

    def reduced_terms(self, q, q_dot, xp=math, p=None):
        p = p or self._p
        mt, it = p["mass"], p["inertia"]
        s, c = xp.sin(q[2]), xp.cos(q[2])
        Cp = self.stream.value_slope(q[1], xp)[1]
        zero = 0.0 * s
        M1 = [[mt + zero, zero], [zero, it + zero]]          # S^T M S
        V1 = [[zero, zero], [zero, zero]]                    # S^T M S' = 0, V = 0
        G1 = [mt * s * Cp * q_dot[1], zero]                  # S^T M eta'
        if self._heading:
            B1 = [[1.0 + zero, zero], [zero, 1.0 + zero]]
        else:
            B1 = [[2.0 * s * c, zero], [zero, 1.0 + zero]]   # diag(sin 2 theta, 1)
        return M1, V1, G1, B1

    def reduced_rhs(self, q, z_dot, tau, xp=math, p=None):
        p = p or self._p
        mt, it = p["mass"], p["inertia"]
        s, c = xp.sin(q[2]), xp.cos(q[2])
        C, Cp = self.stream.value_slope(q[1], xp)
        x_dot = c * z_dot[0]
        b11 = 1.0 if self._heading else 2.0 * s * c
        q_dot = [s * z_dot[0] + C, x_dot, z_dot[1]]
        z_ddot = [(b11 * tau[0] - mt * s * Cp * x_dot) / mt, tau[1] / it]
        return q_dot, z_ddot

    def multiplier(self, q, z_dot, z_ddot, tau, xp=math, p=None):
        # J^T J = 1;  lambda = J^T (M q'' - B tau) = mt (theta' s' + cos th C'(x) x') - J^T B tau
        p = p or self._p
        mt = p["mass"]
        s, c = xp.sin(q[2]), xp.cos(q[2])
        Cp = self.stream.value_slope(q[1], xp)[1]
        x_dot = c * z_dot[0]
        jtb = 0.0 if self._heading else (c * c - s * s) * tau[0]
        return [mt * (z_dot[1] * z_dot[0] + c * Cp * x_dot) - jtb]

    def constraint_residual(self, q, q_dot, xp=math, p=None):
        c, s = xp.cos(q[2]), xp.sin(q[2])
        C = self.stream.value_slope(q[1], xp)[0]
        return [c * q_dot[0] - s * q_dot[1] - C * c]

    def describe(self) -> str:
        return (f"boat_on_river(m={self.mass}, I={self.inertia}, m0={self.m0}, I0={self.I0}, "
                f"stream={self.stream!r}, input_matrix={self.input_matrix})")
