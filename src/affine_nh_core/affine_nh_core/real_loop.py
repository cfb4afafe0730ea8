"""What a real vehicle adds to the loop, offline: actuation delay, the thrusters' own saturation and
first-order lag, and measurement noise (design choices beyond the paper; docs/core.md).

Both classes work on lists of components that are Python floats (one run) or numpy arrays of shape
(N,) (a batch), so the offline loop, the batch and plant_node share one implementation.

Actuation, per plant step h = integrator_dt (a control period is n_sub plant steps):
    u(t)   = tau_cmd issued at t - D, zero before the first command    run.actuation_delay D = d h
    u_sat  = clip(u, -plant.tau_limit, plant.tau_limit)
    y     += (1 - exp(-h / T)) (u_sat - y), held over the step          plant.actuator_time_constant T
Measurement: q_m = q + n_q, q'_m = q' + n_q' (Gaussian, run.measurement_noise, run.seed), and z, z'
recovered from them as a bridge does: z' = S1(q_m) (q'_m - eta(q_m)), z_i = q_m[j] where z_i is a
coordinate (model.z_from_q), the others integrated with the trapezoidal rule.
"""
from __future__ import annotations

import math

import numpy as np

from .controller import _per_component
from .errors import ConfigError
from .model import solve_small


class Actuation:
    """Delay line, saturation and first-order lag between the controller's tau and the plant's."""

    def __init__(self, r: int, n_sub: int, h: float, delay_steps, time_constant: float = 0.0,
                 tau_limit=(0.0,), runs: int | None = None):
        self.r, self.n_sub, self.h, self.runs = r, int(n_sub), float(h), runs
        self.delay = np.asarray(delay_steps, dtype=int) if runs is not None else int(delay_steps)
        max_delay = int(np.max(self.delay))
        self.length = max_delay // self.n_sub + 2           # commands kept: enough for the longest delay
        self.limit = [v if v > 0.0 else math.inf for v in _per_component(tau_limit, r, 0.0)]
        self.alpha = 1.0 - math.exp(-self.h / time_constant) if time_constant > 0.0 else 1.0
        self.reset()

    @property
    def identity(self) -> bool:
        """True when the chain changes nothing (no delay, limit or lag)."""
        return (not np.any(self.delay)) and self.alpha == 1.0 and all(v == math.inf for v in self.limit)

    def reset(self) -> None:
        if self.runs is None:
            self.history = [[0.0] * self.r for _ in range(self.length)]
        else:
            self.history = np.zeros((self.length, self.r, self.runs))
        self.output = [0.0 if self.runs is None else np.zeros(self.runs)] * self.r
        self.period = 0

    def schedule(self, tau_cmd: list) -> list:
        """Accept the command of this control period; return [(tau_applied, steps), ...] covering its
        n_sub plant steps (consecutive equal values merged for a single run)."""
        k = self.period
        self.history[k % self.length] = list(tau_cmd) if self.runs is None else np.array(tau_cmd, dtype=float)
        self.period += 1
        segments, source = [], None
        for j in range(self.n_sub):
            step = k * self.n_sub + j
            if self.alpha == 1.0 and self.runs is not None and segments:
                index = (step - self.delay) // self.n_sub
                if np.array_equal(index, source):   # same commands as the previous plant step: same input
                    segments[-1][1] += 1
                    continue
            source = (step - self.delay) // self.n_sub
            u = self._delayed(step)
            u = [min(max(u[i], -self.limit[i]), self.limit[i]) if self.runs is None
                 else np.clip(u[i], -self.limit[i], self.limit[i]) for i in range(self.r)]
            if self.alpha != 1.0:
                u = [self.output[i] + self.alpha * (u[i] - self.output[i]) for i in range(self.r)]
            self.output = u
            if segments and self.runs is None and segments[-1][0] == u:
                segments[-1][1] += 1
            else:
                segments.append([u, 1])
        return [(u, steps) for u, steps in segments]

    def _delayed(self, step: int) -> list:
        if self.runs is None:
            c = (step - self.delay) // self.n_sub
            return list(self.history[c % self.length]) if c >= 0 else [0.0] * self.r
        c = (step - self.delay) // self.n_sub                 # (N,) command index per run
        delayed = self.history[c % self.length, :, np.arange(self.runs)]       # (N, r)
        return [np.where(c >= 0, delayed[:, i], 0.0) for i in range(self.r)]


class MeasurementNoise:
    """q, q' with Gaussian noise and z, z' recovered from them (see the module docstring)."""

    def __init__(self, model, std, seed: int, z0, Ts: float, runs: int | None = None):
        n = model.n
        self.model, self.n, self.Ts, self.runs = model, n, float(Ts), runs
        self.std = np.asarray(_per_component(std, 2 * n, 0.0), dtype=float)
        self.rng = np.random.default_rng(seed)
        self.z0 = [v for v in z0]
        self.reset()

    @property
    def identity(self) -> bool:
        return not np.any(self.std)

    def reset(self) -> None:
        self.z = None
        self.z_dot = None

    def measure(self, q: list, q_dot: list, xp=math) -> tuple:
        """(q_m, q'_m, z_m, z'_m) at the next control sample."""
        n, model = self.n, self.model
        draw = self.rng.standard_normal(2 * n if self.runs is None else (2 * n, self.runs))
        noise = (draw * self.std if self.runs is None else draw * self.std[:, None])
        if self.runs is None:
            noise = noise.tolist()
        q_m = [q[i] + noise[i] for i in range(n)]
        qd_m = [q_dot[i] + noise[n + i] for i in range(n)]
        z_dot = self._z_dot(q_m, qd_m, xp)
        if self.z is None:
            z = [self.z0[i] if self.runs is None else np.broadcast_to(self.z0[i], (self.runs,)).astype(float)
                 for i in range(len(z_dot))]
        else:
            z = [self.z[i] + 0.5 * self.Ts * (self.z_dot[i] + z_dot[i]) for i in range(len(z_dot))]  # trapezoid
        for i, j in model.z_from_q.items():
            z[i] = q_m[j]
        self.z, self.z_dot = z, z_dot
        return q_m, qd_m, list(z), list(z_dot)

    def _z_dot(self, q: list, q_dot: list, xp) -> list:
        """z' = S1(q)(q' - eta(q)) = (S^T S)^-1 S^T (q' - eta), S from the model's kinematics (q' = S z' + eta)."""
        model = self.model
        k = model.n - model.m
        zero = [0.0 * q[0]] * k
        eta = model.kinematics(q, zero, xp)
        S = [[a - b for a, b in zip(model.kinematics(q, [1.0 if c == i else 0.0 for c in range(k)], xp), eta)]
             for i in range(k)]                                                  # columns of S
        v = [q_dot[i] - eta[i] for i in range(model.n)]
        g = [[sum(S[a][i] * S[b][i] for i in range(model.n)) for b in range(k)] for a in range(k)]  # S^T S
        w = [sum(S[a][i] * v[i] for i in range(model.n)) for a in range(k)]                       # S^T v
        return solve_small(g, w)          # closed form for k <= 2: floats or arrays over runs


def build_actuation(config, r: int, runs: int | None = None, delays=None, period: float | None = None) -> Actuation:
    """The Actuation of a configuration, scheduled per `period` (default the control period; per-run
    delays in plant steps for a batch).  ConfigError when the delay is not whole plant steps of it."""
    from .plant import substeps
    period = config.control_period if period is None else period
    n_sub = substeps(period, config.run.integrator_dt)
    h = period / n_sub
    if delays is None:
        d = config.run.actuation_delay / h
        if abs(d - round(d)) > 1e-6 * max(1.0, d):
            raise ConfigError("run.actuation_delay", f"must be a whole number of plant steps ({h:.6g} s here), "
                                                     f"got {config.run.actuation_delay!r}")
        delays = int(round(d))
    return Actuation(r, n_sub, h, delays, config.plant.actuator_time_constant, config.plant.tau_limit, runs)


def build_noise(config, model, runs: int | None = None, z0=None, period: float | None = None) -> MeasurementNoise:
    """The MeasurementNoise of a configuration, sampled every `period` (default the control period)."""
    return MeasurementNoise(model, config.run.measurement_noise, max(config.run.seed, 0),
                            config.plant.z0 if z0 is None else z0,
                            config.control_period if period is None else period, runs)
