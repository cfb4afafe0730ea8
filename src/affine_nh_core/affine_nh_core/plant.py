"""The exact constrained plant: integrates (q, z, z') in reduced coordinates.

    q'  = S(q) z' + eta(q)                                             (7)
    S^T M S z'' = S^T (B tau - M (S' z' + eta') - V q' - G)            (8) projected with S^T
    J lambda = M q'' + V q' + G - B tau   (least squares, m x m)        (1)

Every admissible velocity satisfies the constraint (2) by construction, so J^T q' - A stays at
rounding level with no Baumgarte terms.  tau is held (zero-order hold) over each `advance`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._validate import all_finite, as_list, as_scalar
from .errors import InvalidInputError, SimulationDivergedError, format_vector
from .model import ConstrainedModel


def check_z_from_q(where: str, q0, z0, model: ConstrainedModel, which: str = "") -> None:
    """Raise InvalidInputError when a z component that equals a q component (model.z_from_q, e.g. the
    heading z2 = theta) starts at another value: the controller would track a z that is not the vehicle's."""
    for i, j in model.z_from_q.items():
        if abs(z0[i] - q0[j]) > 1e-9 * (1.0 + abs(q0[j])):
            raise InvalidInputError(f"{where}z0[{i}]{which}: is {model.z_names[i]} and must equal {where}q0[{j}]="
                                    f"{q0[j]!r}, got {z0[i]!r}")


def substeps(duration: float, integrator_dt: float) -> int:
    """Number of equal RK4 substeps over `duration`: ceil(duration / integrator_dt), at least 1
    (each exactly integrator_dt when it divides duration)."""
    return max(1, int(math.ceil(duration / integrator_dt - 1e-9)))


def rk4_substeps(rhs, q: list, z: list, z_dot: list, h: float, n_sub: int):
    """n_sub classical RK4 steps of length h of y = (q, z, z'), y' = (q', z', z'') with
    (q', z'') = rhs(q, z') (tau held by the caller).  Components are floats, or numpy arrays of
    shape (N,) for a batch of runs.  Returns the new (q, z, z')."""
    h2, h6 = 0.5 * h, h / 6.0
    rn, rk = range(len(q)), range(len(z))
    zd = z_dot
    for _ in range(n_sub):
        k1q, k1a = rhs(q, zd)
        q2 = [q[i] + h2 * k1q[i] for i in rn]
        zd2 = [zd[i] + h2 * k1a[i] for i in rk]
        k2q, k2a = rhs(q2, zd2)
        q3 = [q[i] + h2 * k2q[i] for i in rn]
        zd3 = [zd[i] + h2 * k2a[i] for i in rk]
        k3q, k3a = rhs(q3, zd3)
        q4 = [q[i] + h * k3q[i] for i in rn]
        zd4 = [zd[i] + h * k3a[i] for i in rk]
        k4q, k4a = rhs(q4, zd4)
        q = [q[i] + h6 * (k1q[i] + 2.0 * (k2q[i] + k3q[i]) + k4q[i]) for i in rn]
        z = [z[i] + h6 * (zd[i] + 2.0 * (zd2[i] + zd3[i]) + zd4[i]) for i in rk]   # z' stages are zd..zd4
        zd = [zd[i] + h6 * (k1a[i] + 2.0 * (k2a[i] + k3a[i]) + k4a[i]) for i in rk]
    return q, z, zd


@dataclass(frozen=True)
class PlantState:
    """State of the plant at time t (numpy arrays; multiplier uses the tau held before t)."""

    t: float
    q: np.ndarray
    q_dot: np.ndarray
    z: np.ndarray
    z_dot: np.ndarray
    multiplier: np.ndarray
    constraint_residual: np.ndarray


class ConstrainedPlant:
    """Simulated plant of a ConstrainedModel, fixed-step RK4 (default) or scipy solve_ivp ("scipy")."""

    METHODS = ("rk4", "scipy")

    def __init__(self, model: ConstrainedModel, q0, z0, z_dot0, integrator_dt: float,
                 method: str = "rk4", t0: float = 0.0, rtol: float = 1e-10, atol: float = 1e-12):
        self.model = model
        if method not in self.METHODS:
            raise InvalidInputError(f"method: must be one of {self.METHODS}, got {method!r}")
        self.method = method
        self.integrator_dt = as_scalar("integrator_dt", integrator_dt)
        if self.integrator_dt <= 0.0:
            raise InvalidInputError(f"integrator_dt: must be > 0, got {integrator_dt!r}")
        self.rtol, self.atol = float(rtol), float(atol)
        self.reset(q0, z0, z_dot0, t0)

    # ---- public API -------------------------------------------------------------------------
    def reset(self, q0, z0, z_dot0, t0: float = 0.0) -> None:
        """Set the state; the held tau is zero until the first advance."""
        model = self.model
        q = as_list("q0", q0, model.n)
        z = as_list("z0", z0, model.k)
        z_dot = as_list("z_dot0", z_dot0, model.k)
        check_z_from_q("", q, z, model)
        t0 = as_scalar("t0", t0)
        tau = [0.0] * model.r
        try:
            outputs = self._outputs(q, z_dot, tau)
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
            outputs = (exc,)
        if len(outputs) == 1 or not all_finite(*outputs):
            raise InvalidInputError(f"initial state q0={format_vector(q)}, z_dot0={format_vector(z_dot)}: gives a "
                                    f"non-finite q_dot or multiplier {self._describe_outputs(outputs)}")
        self._t = t0
        self._q, self._z, self._z_dot = q, z, z_dot
        self._tau = tau
        self._q_dot, self._multiplier, self._residual = outputs
        self._state_cache = None

    @property
    def t(self) -> float:
        return self._t

    @property
    def state(self) -> PlantState:
        if self._state_cache is None:
            self._state_cache = PlantState(self._t, np.array(self._q), np.array(self._q_dot), np.array(self._z),
                                           np.array(self._z_dot), np.array(self._multiplier),
                                           np.array(self._residual))
        return self._state_cache

    def advance(self, tau, duration: float) -> PlantState:
        """Hold tau for `duration` seconds and return the new state.

        Substeps: ceil(duration / integrator_dt) equal steps (exactly integrator_dt when it divides
        duration).  Raises InvalidInputError for bad tau/duration and SimulationDivergedError if the
        state becomes non-finite; in both cases the plant state is unchanged.
        """
        tau_l = as_list("tau", tau, self.model.r)
        duration = as_scalar("duration", duration)
        if duration <= 0.0:
            raise InvalidInputError(f"duration: must be > 0, got {duration}")
        self._advance(tau_l, duration)
        return self.state

    # ---- fast internals (lists of floats) ---------------------------------------------------
    def _substeps(self, duration: float) -> int:
        return substeps(duration, self.integrator_dt)

    def _advance(self, tau: list, duration: float) -> None:
        try:
            if self.method == "scipy":
                q, z, z_dot = self._advance_scipy(tau, duration)
            else:
                q, z, z_dot = self._advance_rk4(tau, duration)
            outputs = self._outputs(q, z_dot, tau)
        except (ValueError, OverflowError, ZeroDivisionError) as exc:  # math.sin(inf), overflow, ...
            raise SimulationDivergedError(
                f"plant state became non-finite over [{self._t:.6g}, {self._t + duration:.6g}] s with "
                f"tau={format_vector(tau)}: {exc}") from None
        if not all_finite(q, z, z_dot, *outputs):  # the multiplier can overflow while q, z, z' are finite
            raise SimulationDivergedError(
                f"plant state became non-finite over [{self._t:.6g}, {self._t + duration:.6g}] s with "
                f"tau={format_vector(tau)}: q={format_vector(q)}, z_dot={format_vector(z_dot)}, "
                f"{self._describe_outputs(outputs)}")
        self._q, self._z, self._z_dot = q, z, z_dot
        self._tau = tau
        self._t += duration
        self._q_dot, self._multiplier, self._residual = outputs
        self._state_cache = None

    def _outputs(self, q: list, z_dot: list, tau: list) -> tuple:
        """(q', lambda with the held tau, constraint residual) at the state (q, z')."""
        model = self.model
        q_dot, z_ddot = model.reduced_rhs(q, z_dot, tau)
        return q_dot, model.multiplier(q, z_dot, z_ddot, tau), model.constraint_residual(q, q_dot)

    @staticmethod
    def _describe_outputs(outputs) -> str:
        if len(outputs) == 1:
            return f"({outputs[0]})"
        return f"q_dot={format_vector(outputs[0])}, multiplier={format_vector(outputs[1])}"

    def _advance_rk4(self, tau, duration):
        n_sub = self._substeps(duration)
        rhs = self.model.reduced_rhs
        return rk4_substeps(lambda q, zd: rhs(q, zd, tau), self._q, self._z, self._z_dot, duration / n_sub, n_sub)

    def _advance_scipy(self, tau, duration):
        from scipy.integrate import solve_ivp

        model = self.model
        n, k = model.n, model.k

        def f(_t, y):
            q, zd = y[:n].tolist(), y[n + k:].tolist()
            q_dot, z_ddot = model.reduced_rhs(q, zd, tau)
            return np.concatenate([q_dot, zd, z_ddot])

        y0 = np.concatenate([self._q, self._z, self._z_dot])
        sol = solve_ivp(f, (self._t, self._t + duration), y0, method="DOP853", rtol=self.rtol, atol=self.atol,
                        max_step=self.integrator_dt * 10)
        if not sol.success:
            raise SimulationDivergedError(f"solve_ivp failed at t={self._t:.6g}: {sol.message}")
        y = sol.y[:, -1]
        return y[:n].tolist(), y[n:n + k].tolist(), y[n + k:].tolist()
