"""The adaptive motion/force controller of the paper: eq. (11)-(13), (15), (19), (20), Remark 4.

At each sample k (period Ts, t_k = k Ts, k = 0 right after construction or reset):

    e1 = z_d - z,   e1' = z_d' - z',   e2 = e1' + alpha1 e1                 (11), (13)
    e_lambda = lambda - lambda_d,  lambda_c = lambda_d - k_lambda e_lambda  (12), (15)
    Theta_hat_k = Theta_hat_0 + (|e2_k|_1 - |e2_0|_1)/gamma
                  + (alpha2/gamma) trapz(|e2|_1, 0..k)                       Remark 4 / (20)
    mu_k = (ks + 1)(e2_k - e2_0)
           + trapz((ks + 1) alpha2 e2 + Theta_hat sgn(e2), 0..k)             (19), so mu_0 = 0
    tau = (S^T B)^-1 (M1 z_d'' + V1 z_d' + G1 + mu)                          (15) projected with S^T

with M1 = S^T M0, V1 = S^T V0, G1 = S^T G0 of the NOMINAL model (M0 = M_nom S,
V0 = M_nom S' + V_nom S, G0 = M_nom eta' + V_nom eta + G_nom) at the measured q, q', and
S^T S1^T = I.  Under this projection the -J lambda_c term of (15) vanishes (S^T J = 0): the
multiplier is not steered by k_lambda.  lambda_c is reported as `multiplier_command` only; e_lambda
stays bounded because the physics bounds it (Theorem 1 (iii)).  The integrals are kept in
incremental (telescoped) form, identical to the closed forms above for constant gains.

RobustOptions (all off by default; beyond the paper, see docs/core.md) change (19), (20) and the
output: a boundary layer sat(e2/phi) for sgn(e2) in (19), a dead zone and sigma-leakage on the
increments of Theta_hat, a projection onto [0, theta_hat_max], and a saturation of tau with
conditional integration of (19) (anti-windup).  With every option off, `_update` runs the exact law
above, the same floating-point operations.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from . import schema
from ._validate import all_finite, as_list, as_scalar
from .errors import ConfigError, InvalidInputError, SingularInputMatrixError, format_vector, AffineNHError
from .model import ConstrainedModel, condition_number_small, solve_small

#: Default bound on cond(S^T B) above which the controller refuses to invert it.  With the paper's
#: B, cond = 1/|sin 2 theta|, so 100 rejects |theta| < 0.005 rad around 0 and pi/2: tau would be
#: amplified by more than 100x there.
DEFAULT_SINGULARITY_CONDITION_MAX = schema.default("controller.singularity_condition_max")


@dataclass(frozen=True)
class ControllerGains:
    """Design gains; the proof of Theorem 1 needs alpha1 > 1/2, alpha2 > 1, ks > 0, gamma > 0
    (defaults and ranges: parameters.yaml's controller.*)."""

    alpha1: float = schema.default("controller.alpha1")
    alpha2: float = schema.default("controller.alpha2")
    ks: float = schema.default("controller.ks")
    k_lambda: float = schema.default("controller.k_lambda")
    gamma: float = schema.default("controller.gamma")
    theta_hat0: float = schema.default("controller.theta_hat0")

    def validate(self) -> "ControllerGains":
        """Return self if every gain is in range, else raise ConfigError naming the key."""
        for key in ("alpha1", "alpha2", "ks", "k_lambda", "gamma", "theta_hat0"):
            value = getattr(self, key)
            try:
                if isinstance(value, (str, bytes, bool)):  # float("2") and float(True) would pass, then
                    raise TypeError                        # update() fails on "2" + 1.0
                v = float(value)
            except (TypeError, ValueError):
                raise ConfigError(f"controller.{key}", f"must be a number, got {value!r}") from None
            if not math.isfinite(v):
                raise ConfigError(f"controller.{key}", f"must be finite, got {value!r}")
            entry = schema.config_entries()[f"controller.{key}"]
            if not entry.range.contains(v):
                raise ConfigError(f"controller.{key}", f"{entry.error_text()}, got {value!r}")
        return self


@dataclass(frozen=True)
class ControllerOutput:
    """Everything the controller computed at one sample (numpy arrays, theta_hat a float)."""

    tau: np.ndarray
    e1: np.ndarray
    e1_dot: np.ndarray
    e2: np.ndarray
    mu: np.ndarray
    theta_hat: float
    multiplier_error: np.ndarray
    multiplier_command: np.ndarray
    condition_number: float = 1.0
    step: int = 0
    saturated: bool = False            # controller.tau_limit clipped tau (RobustOptions)
    adaptation_frozen: bool = False    # controller.adaptation_dead_zone held Theta_hat


def _sgn(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


def integrals_step(gains: ControllerGains, Ts: float, e2: list, previous, sign=_sgn):
    """One sample of eq. (19) and of Remark 4's closed form of (20), trapezoidal rule at period Ts.

    e2: the k components of e2_k (floats; or numpy arrays over runs, with sign=np.sign).
    previous: None at t = 0, else the (theta_hat, mu, f, e2, l1) of the previous sample.
    Returns (theta_hat, mu, f, e2, l1): f is the integrand of (19), l1 = |e2_k|_1."""
    a2, ks1, gam = gains.alpha2, gains.ks + 1.0, gains.gamma
    rk = range(len(e2))
    l1 = sum(abs(v) for v in e2)
    if previous is None:
        theta_hat = float(gains.theta_hat0)
        mu = [v - v for v in e2]                                                       # (19) at t = 0
    else:
        theta_p, mu_p, f_p, e2_p, l1_p = previous
        theta_hat = theta_p + (l1 - l1_p) / gam + (a2 / gam) * 0.5 * Ts * (l1_p + l1)  # Remark 4
    f = [ks1 * a2 * e2[i] + theta_hat * sign(e2[i]) for i in rk]                       # integrand of (19)
    if previous is not None:
        mu = [mu_p[i] + ks1 * (e2[i] - e2_p[i]) + 0.5 * Ts * (f_p[i] + f[i]) for i in rk]  # (19)
    return theta_hat, mu, f, e2, l1


@dataclass(frozen=True)
class RobustOptions:
    """Robust modifications of eq. (19), (20) and of tau (design choices beyond the paper; docs/core.md).

    boundary_layer: phi per component of e2 (one value: all components); 0 means sgn, as in (19).
    adaptation_dead_zone: delta; Theta_hat is frozen while |e2|_1 < delta, and adapts on |e2|_1 - delta
    outside (Remark 4 with the dead-zone function max(|e2|_1 - delta, 0), continuous at the edge).
    theta_hat_max: projection of Theta_hat onto [0, theta_hat_max]; 0 means no projection.
    leakage: sigma of the sigma-modification Theta_hat' += -sigma (Theta_hat - Theta_hat0).
    tau_limit: |tau_i| <= tau_limit_i (N, N m; one value: all inputs), with anti-windup of the mu
    integral; 0 means no limit on that input."""

    boundary_layer: tuple = ()
    adaptation_dead_zone: float = 0.0
    theta_hat_max: float = 0.0
    leakage: float = 0.0
    tau_limit: tuple = ()

    @property
    def active(self) -> bool:
        """True when any option changes the law (the controller then runs the robust path)."""
        return (any(v != 0.0 for v in self.boundary_layer) or self.adaptation_dead_zone != 0.0
                or self.theta_hat_max != 0.0 or self.leakage != 0.0 or any(v != 0.0 for v in self.tau_limit))

    def validate(self, k: int, r: int, theta_hat0: float, control_period: float) -> "RobustOptions":
        """Return self if every option fits k components of e2, r inputs and the gains; else ConfigError."""
        for key, values, lengths in (("boundary_layer", self.boundary_layer, (0, 1, k)),
                                     ("tau_limit", self.tau_limit, (0, 1, r))):
            _check_numbers(key, values)
            if len(values) not in lengths:
                raise ConfigError(f"controller.{key}", f"must have {' or '.join(str(n) for n in lengths[1:])} "
                                  f"value(s) ({'components of e2' if key == 'boundary_layer' else 'inputs'}), "
                                  f"got {len(values)}: {list(values)}")
        for key in ("adaptation_dead_zone", "theta_hat_max", "leakage"):
            _check_numbers(key, (getattr(self, key),))
        if 0.0 < self.theta_hat_max < theta_hat0:
            raise ConfigError("controller.theta_hat_max", f"must be >= controller.theta_hat0={theta_hat0!r} "
                                                          f"(or 0: no projection), got {self.theta_hat_max!r}")
        if self.leakage * control_period >= 1.0:
            raise ConfigError("controller.leakage", f"must be < control_rate_hz={1.0 / control_period:g} "
                                                    f"(sigma Ts < 1 keeps the discrete leakage monotone), "
                                                    f"got {self.leakage!r}")
        return self

    def phi(self, k: int) -> list:
        """The boundary layer as k floats (0: sgn)."""
        return _per_component(self.boundary_layer, k, 0.0)

    def limits(self, r: int) -> list:
        """tau_limit as r floats (inf: no limit)."""
        return [v if v > 0.0 else math.inf for v in _per_component(self.tau_limit, r, 0.0)]


def _per_component(values, count: int, default: float) -> list:
    """One value for all components, one per component, or none (the default for all)."""
    values = [float(v) for v in values]
    return values * count if len(values) == 1 else (values or [default] * count)


def _check_numbers(key: str, values) -> None:
    for v in values:
        if isinstance(v, (str, bytes, bool)) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0.0:
            raise ConfigError(f"controller.{key}", f"must be finite numbers >= 0, got {v!r}")


class ScalarOps:
    """Elementwise helpers of robust_integrals_step for Python floats (ArrayOps: numpy arrays over runs)."""

    @staticmethod
    def switch(e: float, phi: float) -> float:
        """sat(e/phi), or sgn(e) for phi = 0."""
        if phi == 0.0:
            return _sgn(e)
        v = e / phi
        return 1.0 if v > 1.0 else (-1.0 if v < -1.0 else v)

    @staticmethod
    def where(condition, a, b):
        return a if condition else b

    positive = staticmethod(lambda v: v if v > 0.0 else 0.0)

    @staticmethod
    def clip(v, lo, hi):
        return lo if v < lo else (hi if v > hi else v)


class ArrayOps:
    """The helpers of ScalarOps on numpy arrays of shape (N,) (the batch)."""

    @staticmethod
    def switch(e, phi):
        safe = np.where(phi > 0.0, phi, 1.0)
        return np.where(phi > 0.0, np.clip(e / safe, -1.0, 1.0), np.sign(e))

    where = staticmethod(np.where)
    clip = staticmethod(np.clip)
    positive = staticmethod(lambda v: np.maximum(v, 0.0))


def robust_integrals_step(gains: ControllerGains, options: RobustOptions, phi: list, Ts: float, e2: list,
                          previous, ops=ScalarOps):
    """integrals_step with the options (phi: k boundary layers, floats or arrays over runs).  A separate
    function so that integrals_step, the paper's law, keeps its floating-point operations unchanged.

    Returns (theta_hat, mu, f, e2, l1, increments, frozen): increments are the trapezoid terms of
    the mu integral (what anti-windup may drop), frozen whether the dead zone held Theta_hat."""
    a2, ks1, gam = gains.alpha2, gains.ks + 1.0, gains.gamma
    sigma, delta, theta_max = options.leakage, options.adaptation_dead_zone, options.theta_hat_max
    rk = range(len(e2))
    l1 = sum(abs(v) for v in e2)
    frozen = False
    if previous is None:
        theta_hat = float(gains.theta_hat0)
    else:
        theta_p, mu_p, f_p, e2_p, l1_p = previous[:5]
        d, d_p = l1, l1_p
        if delta:   # dead zone: Remark 4 on d = max(|e2|_1 - delta, 0), so its increments telescope (no ratchet)
            d, d_p = ops.positive(l1 - delta), ops.positive(l1_p - delta)
        increment = (d - d_p) / gam + (a2 / gam) * 0.5 * Ts * (d_p + d)            # Remark 4
        if sigma:
            increment = increment - sigma * Ts * (theta_p - gains.theta_hat0)     # sigma-modification
        if delta:
            frozen = l1 < delta                                                  # frozen in the zone
            theta_hat = ops.where(frozen, theta_p, theta_p + increment)
        else:
            theta_hat = theta_p + increment
    if theta_max:
        theta_hat = ops.clip(theta_hat, 0.0, theta_max)                          # projection
    switch = ops.switch
    f = [ks1 * a2 * e2[i] + theta_hat * switch(e2[i], phi[i]) for i in rk]      # (19), sat(e2/phi)
    if previous is None:
        increments = [v - v for v in e2]
        mu = [v - v for v in e2]
    else:
        increments = [0.5 * Ts * (f_p[i] + f[i]) for i in rk]
        mu = [mu_p[i] + ks1 * (e2[i] - e2_p[i]) + increments[i] for i in rk]     # (19)
    return theta_hat, mu, f, e2, l1, increments, frozen


def saturate(tau: list, limit, ops=ScalarOps) -> tuple:
    """(tau clipped to +-limit, per-input flags of the clipped inputs)."""
    clipped = [ops.clip(tau[i], -limit[i], limit[i]) for i in range(len(tau))]
    return clipped, [abs(tau[i]) > limit[i] for i in range(len(tau))]


def anti_windup(mu: list, increments: list, B1_inverse, tau: list, saturated: list, ops=ScalarOps) -> list:
    """mu without the integral increments that push a saturated input further (conditional integration).

    Increment i drops when, for some saturated input j, sign(tau_j) (B1^-1)_ji increments_i > 0."""
    rr = range(len(tau))
    out = []
    for i in range(len(mu)):
        push = saturated[0] & (tau[0] * B1_inverse[0][i] * increments[i] > 0.0)
        for j in rr[1:]:
            push = push | (saturated[j] & (tau[j] * B1_inverse[j][i] * increments[i] > 0.0))
        out.append(ops.where(push, mu[i] - increments[i], mu[i]))
    return out


def inverse_small(a) -> list:
    """Inverse of a small square matrix given as nested lists (closed form for 2x2, else by columns)."""
    k = len(a)
    if k == 2:
        det = a[0][0] * a[1][1] - a[0][1] * a[1][0]
        return [[a[1][1] / det, -a[0][1] / det], [-a[1][0] / det, a[0][0] / det]]
    columns = [solve_small(a, [1.0 if i == j else 0.0 for i in range(k)]) for j in range(k)]
    return [[columns[j][i] for j in range(k)] for i in range(k)]


class AdaptiveController:
    """Adaptive tracking controller at a fixed sample period; see the module docstring."""

    def __init__(self, nominal_model: ConstrainedModel, gains: ControllerGains, control_period: float,
                 singularity_condition_max: float = DEFAULT_SINGULARITY_CONDITION_MAX,
                 options: RobustOptions = RobustOptions()):
        self.nominal_model = nominal_model
        if nominal_model.r != nominal_model.k:
            raise InvalidInputError(f"nominal_model: S^T B must be square, got r={nominal_model.r}, "
                                    f"n-m={nominal_model.k}")
        self.control_period = as_scalar("control_period", control_period)
        if self.control_period <= 0.0:
            raise InvalidInputError(f"control_period: must be > 0, got {control_period!r}")
        cmax = as_scalar("singularity_condition_max", singularity_condition_max)
        if cmax <= 1.0:
            raise ConfigError("controller.singularity_condition_max", f"must be > 1, got {singularity_condition_max!r}")
        self.singularity_condition_max = cmax
        self.gains = gains.validate()
        self.set_options(options)
        self.reset()

    # ---- public API -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the integrals: the next update is t = 0 of eq. (19) (mu = 0, Theta_hat = Theta_hat0)."""
        self._step = 0
        self._integrals = None  # (theta_hat, mu, f, e2, l1) of the last accepted sample

    def set_gains(self, gains: ControllerGains) -> None:
        """Replace the gains (validated, also against the options; on ConfigError the old gains stay). Integrals continue."""
        self.set_options(self.options, gains)

    def set_options(self, options: RobustOptions, gains: ControllerGains | None = None) -> None:
        """Replace the robust options (and the gains, at once), validated; on ConfigError nothing changes."""
        gains = (gains or self.gains).validate()
        mdl = self.nominal_model
        options = options.validate(mdl.k, mdl.r, gains.theta_hat0, self.control_period)
        self.gains, self.options = gains, options
        self._phi = options.phi(mdl.k)
        self._limits = options.limits(mdl.r)
        self._robust = options.active
        self._limited = self._robust and any(v != math.inf for v in self._limits)
        if not self._robust and getattr(self, "_integrals", None) is not None:
            self._integrals = self._integrals[:5]   # the exact law's state (theta_hat, mu, f, e2, l1)

    @property
    def step_count(self) -> int:
        """Number of accepted updates since construction/reset."""
        return self._step

    @property
    def theta_hat(self) -> float:
        return float(self.gains.theta_hat0) if self._integrals is None else self._integrals[0]

    @property
    def mu(self) -> np.ndarray:
        return np.zeros(self.nominal_model.k) if self._integrals is None else np.array(self._integrals[1])

    def update(self, q, q_dot, z, z_dot, multiplier, reference_sample) -> ControllerOutput:
        """One control period.  Validates every input (InvalidInputError names it) and raises
        SingularInputMatrixError when cond(S^T B) exceeds the threshold; then the state is untouched."""
        mdl = self.nominal_model
        n, k, m = mdl.n, mdl.k, mdl.m
        for name in ("z_d", "z_d_dot", "z_d_ddot", "multiplier_d"):
            if not hasattr(reference_sample, name):
                raise InvalidInputError(f"reference_sample: has no field {name!r} (expected a ReferenceSample), "
                                        f"got {type(reference_sample).__name__}")
        args = (as_list("q", q, n), as_list("q_dot", q_dot, n), as_list("z", z, k), as_list("z_dot", z_dot, k),
                as_list("multiplier", multiplier, m),
                as_list("reference z_d", reference_sample.z_d, k),
                as_list("reference z_d_dot", reference_sample.z_d_dot, k),
                as_list("reference z_d_ddot", reference_sample.z_d_ddot, k),
                as_list("reference multiplier_d", reference_sample.multiplier_d, m))
        tau, e1, e1_dot, e2, mu, theta_hat, e_lam, lam_c, cond, saturated, frozen = self._update(*args)
        return ControllerOutput(np.array(tau), np.array(e1), np.array(e1_dot), np.array(e2), np.array(mu),
                                theta_hat, np.array(e_lam), np.array(lam_c), cond, self._step - 1,
                                bool(saturated), bool(frozen))

    # ---- fast internals (lists of floats; used by update and by the offline closed loop) -----
    def _update(self, q, q_dot, z, z_dot, lam, z_d, z_d_dot, z_d_ddot, lam_d):
        if not all_finite(q, q_dot, z, z_dot, lam, z_d, z_d_dot, z_d_ddot, lam_d):
            names = ("q", "q_dot", "z", "z_dot", "multiplier", "reference z_d", "reference z_d_dot",
                     "reference z_d_ddot", "reference multiplier_d")
            for name, v in zip(names, (q, q_dot, z, z_dot, lam, z_d, z_d_dot, z_d_ddot, lam_d)):
                as_list(name, v)
        g = self.gains
        a1 = g.alpha1
        k = len(z)
        rk = range(k)
        e1 = [z_d[i] - z[i] for i in rk]                                   # (11)
        e1_dot = [z_d_dot[i] - z_dot[i] for i in rk]
        e2 = [e1_dot[i] + a1 * e1[i] for i in rk]                          # (13)
        if self._robust:
            integrals = robust_integrals_step(g, self.options, self._phi, self.control_period, e2, self._integrals)
        else:
            integrals = integrals_step(g, self.control_period, e2, self._integrals)  # (19), Remark 4
        theta_hat, mu = integrals[0], integrals[1]
        M1, V1, G1, B1 = self.nominal_model.reduced_terms(q, q_dot)
        cond = condition_number_small(B1)
        if not cond <= self.singularity_condition_max:
            raise SingularInputMatrixError(
                f"S(q)^T B(q) is (near) singular at q={format_vector(q)}: condition number {cond:.3g} "
                f"exceeds controller.singularity_condition_max={self.singularity_condition_max:.3g}",
                q=q, condition_number=cond)
        rhs = [sum(M1[i][j] * z_d_ddot[j] + V1[i][j] * z_d_dot[j] for j in rk) + G1[i] + mu[i] for i in rk]
        tau = solve_small(B1, rhs)                                         # (15) with S^T, S^T S1^T = I
        saturated = False
        if self._limited:
            tau, mu, saturated = self._limit(tau, mu, integrals, B1)
            integrals = (theta_hat, mu) + integrals[2:]
        if not all_finite(tau):
            raise AffineNHError(f"non-finite tau {format_vector(tau)} at q={format_vector(q)}")
        e_lam = [lam[i] - lam_d[i] for i in range(len(lam))]               # (12)
        lam_c = [lam_d[i] - g.k_lambda * e_lam[i] for i in range(len(lam))]
        # commit
        self._step += 1
        self._integrals = integrals
        return tau, e1, e1_dot, e2, mu, theta_hat, e_lam, lam_c, cond, saturated, self._robust and integrals[6]

    def _limit(self, tau: list, mu: list, integrals: tuple, B1: list) -> tuple:
        """tau saturated at controller.tau_limit; mu without the increments that wind it up. (tau, mu, any)."""
        limit = self._limits
        for i in range(len(tau)):
            if not -limit[i] <= tau[i] <= limit[i]:
                break
        else:
            return tau, mu, False                      # within the limits: nothing to do
        rr = range(len(tau))
        flags = [abs(tau[j]) > limit[j] for j in rr]
        B1_inverse = inverse_small(B1)
        mu_aw = anti_windup(mu, integrals[5], B1_inverse, tau, flags)
        tau_aw = list(tau)
        for i in range(len(mu)):                                    # tau is linear in mu, eq. (15)
            change = mu_aw[i] - mu[i]
            if change:
                for j in rr:
                    tau_aw[j] += B1_inverse[j][i] * change
        return [min(max(tau_aw[j], -limit[j]), limit[j]) for j in rr], mu_aw, True


def with_gain(gains: ControllerGains, **changes) -> ControllerGains:
    """Copy of `gains` with some fields changed (validated)."""
    return replace(gains, **changes).validate()
