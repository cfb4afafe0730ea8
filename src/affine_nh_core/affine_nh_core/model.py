"""General constrained mechanical system (paper eq. 1-8) and a numerical check of a model.

    M(q) q'' + V(q, q') q' + G(q) = J(q) lambda + B(q) tau        (1)
    J(q)^T q' = A(q)                                               (2)
    J^T S = 0,  J^T eta = A,  q' = S(q) z' + eta(q)                 (3), (7)

A model supplies the matrices below (numpy, used by checks, plots and generic code) and may
override the *component* methods (`kinematics`, `reduced_rhs`, `reduced_terms`, `multiplier`,
`constraint_residual`) with closed forms.  The component methods work on plain sequences of
components (Python floats with xp=math, or numpy arrays of shape (N,) with xp=numpy for batches)
and take the physical parameters as a dict `p` so that a batch can vary them per run.
The generic versions here derive everything from the matrices, so a new model only has to
write M, V, G, J, A, B, S, eta, S_dot, eta_dot.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .errors import format_vector


def solve_small(a, b):
    """Solve a x = b for a small square matrix given as nested lists (closed form up to 2x2)."""
    k = len(b)
    if k == 1:
        return [b[0] / a[0][0]]
    if k == 2:
        det = a[0][0] * a[1][1] - a[0][1] * a[1][0]
        return [(a[1][1] * b[0] - a[0][1] * b[1]) / det, (a[0][0] * b[1] - a[1][0] * b[0]) / det]
    return np.linalg.solve(np.asarray(a, float), np.asarray(b, float)).tolist()


def condition_number_small(a) -> float:
    """2-norm condition number of a small square matrix (closed form for 1x1 and 2x2)."""
    k = len(a)
    if k == 1:
        return 1.0 if a[0][0] != 0.0 else math.inf
    if k == 2:
        a11, a12, a21, a22 = a[0][0], a[0][1], a[1][0], a[1][1]
        det = abs(a11 * a22 - a12 * a21)
        fro2 = a11 * a11 + a12 * a12 + a21 * a21 + a22 * a22
        if det == 0.0 or fro2 == 0.0:
            return math.inf
        root = math.sqrt(max(fro2 * fro2 - 4.0 * det * det, 0.0))
        s_max2 = 0.5 * (fro2 + root)
        s_min2 = 2.0 * det * det / (fro2 + root)  # = 0.5 (fro2 - root), computed without cancellation
        return math.sqrt(s_max2 / s_min2)
    return float(np.linalg.cond(np.asarray(a, float)))


class ConstrainedModel:
    """Base class of a mechanical system with m affine constraints J(q)^T q' = A(q).

    Subclasses set n, m, r, name, coordinate_names, z_names, input_names, and implement the
    matrix methods.  `z_from_q` maps z indices to q indices where z_i = q_j (e.g. heading).
    """

    n: int = 0
    m: int = 0
    r: int = 0
    name: str = "constrained_model"
    coordinate_names: tuple = ()
    z_names: tuple = ()
    input_names: tuple = ()
    multiplier_names: tuple = ()
    z_from_q: dict = {}

    # ---- matrices (numpy) -------------------------------------------------------------------
    def M(self, q) -> np.ndarray: raise NotImplementedError
    def V(self, q, q_dot) -> np.ndarray: raise NotImplementedError
    def G(self, q) -> np.ndarray: raise NotImplementedError
    def J(self, q) -> np.ndarray: raise NotImplementedError
    def A(self, q) -> np.ndarray: raise NotImplementedError
    def B(self, q) -> np.ndarray: raise NotImplementedError
    def S(self, q) -> np.ndarray: raise NotImplementedError
    def eta(self, q) -> np.ndarray: raise NotImplementedError
    def S_dot(self, q, q_dot) -> np.ndarray: raise NotImplementedError
    def eta_dot(self, q, q_dot) -> np.ndarray: raise NotImplementedError

    def S1(self, q) -> np.ndarray:
        """Left inverse of S: S1 = (S^T S)^-1 S^T, so S1 S = I (Section 2.2)."""
        S = self.S(q)
        return np.linalg.solve(S.T @ S, S.T)

    @property
    def k(self) -> int:
        """Dimension of the internal state z (n - m)."""
        return self.n - self.m

    def params(self) -> dict:
        """Physical parameters used by the component methods (a batch passes arrays instead)."""
        return {}

    # ---- component methods (generic fallbacks; models override with closed forms) -----------
    def kinematics(self, q, z_dot, xp=math, p=None) -> list:
        """q' = S(q) z' + eta(q), eq. (7)."""
        return (self.S(q) @ np.asarray(z_dot, float) + self.eta(q)).tolist()

    def reduced_terms(self, q, q_dot, xp=math, p=None):
        """(M1, V1, G1, B1) of the S^T-projected eq. (8): M1 z'' + V1 z' + G1 = B1 tau.

        M1 = S^T M S, V1 = S^T (M S' + V S), G1 = S^T (M eta' + V eta + G), B1 = S^T B,
        evaluated at q and the (measured or integrated) velocity q_dot.
        """
        S, M, Vm = self.S(q), self.M(q), self.V(q, q_dot)
        St = S.T
        M1 = St @ M @ S
        V1 = St @ (M @ self.S_dot(q, q_dot) + Vm @ S)
        G1 = St @ (M @ self.eta_dot(q, q_dot) + Vm @ self.eta(q) + self.G(q))
        B1 = St @ self.B(q)
        return M1.tolist(), V1.tolist(), G1.tolist(), B1.tolist()

    def reduced_rhs(self, q, z_dot, tau, xp=math, p=None):
        """(q', z'') of the exact plant: S^T M S z'' = S^T (B tau - M (S' z' + eta') - V q' - G)."""
        q_dot = self.kinematics(q, z_dot, xp, p)
        M1, V1, G1, B1 = self.reduced_terms(q, q_dot, xp, p)
        k = len(z_dot)
        rhs = [sum(B1[i][j] * tau[j] for j in range(len(tau)))
               - sum(V1[i][j] * z_dot[j] for j in range(k)) - G1[i] for i in range(k)]
        return q_dot, solve_small(M1, rhs)

    def multiplier(self, q, z_dot, z_ddot, tau, xp=math, p=None) -> list:
        """lambda from J lambda = M q'' + V q' + G - B tau (least squares: (J^T J)^-1 J^T ...)."""
        q_dot = np.asarray(self.kinematics(q, z_dot, xp, p), float)
        zd = np.asarray(z_dot, float)
        q_ddot = self.S(q) @ np.asarray(z_ddot, float) + self.S_dot(q, q_dot) @ zd + self.eta_dot(q, q_dot)
        rhs = self.M(q) @ q_ddot + self.V(q, q_dot) @ q_dot + self.G(q) - self.B(q) @ np.asarray(tau, float)
        J = self.J(q)
        return np.linalg.solve(J.T @ J, J.T @ rhs).tolist()

    def constraint_residual(self, q, q_dot, xp=math, p=None) -> list:
        """J(q)^T q' - A(q), eq. (2)."""
        return (self.J(q).T @ np.asarray(q_dot, float) - self.A(q)).tolist()

    def describe(self) -> str:
        return f"{self.name} (n={self.n}, m={self.m}, r={self.r})"


@dataclass
class ModelCheckReport:
    """Result of check_model: `ok`, and one entry per identity with its error (max abs)."""

    ok: bool
    errors: dict = field(default_factory=dict)
    failures: list = field(default_factory=list)
    tolerance: float = 1e-9

    @property
    def message(self) -> str:
        if self.ok:
            return "all model identities hold"
        return "; ".join(self.failures)

    def __bool__(self) -> bool:
        return self.ok


def check_model(model: ConstrainedModel, q: Sequence[float], q_dot: Sequence[float] | None = None,
                tolerance: float = 1e-9, rng: np.random.Generator | None = None) -> ModelCheckReport:
    """Check a model numerically at q (and velocity q_dot): shapes, J^T S = 0, J^T eta = A, ranks,
    M symmetric positive definite, S' and eta' against finite differences along q_dot, and the
    component closed forms against the generic matrix formulas.  The report names every failure."""
    rng = rng or np.random.default_rng(0)
    n, m, r, k = model.n, model.m, model.r, model.n - model.m
    q = np.asarray(q, float)
    if q_dot is None:
        q_dot = rng.normal(size=n)
    q_dot = np.asarray(q_dot, float)
    errors: dict = {}
    failures: list = []

    def record(name, err, tol):
        errors[name] = float(err)
        if not (err <= tol):
            failures.append(f"{name}: error {err:.3g} exceeds {tol:.1g} at q={format_vector(q)}")

    shapes = {"M": (model.M(q), (n, n)), "V": (model.V(q, q_dot), (n, n)), "G": (model.G(q), (n,)),
              "J": (model.J(q), (n, m)), "A": (model.A(q), (m,)), "B": (model.B(q), (n, r)),
              "S": (model.S(q), (n, k)), "eta": (model.eta(q), (n,)),
              "S_dot": (model.S_dot(q, q_dot), (n, k)), "eta_dot": (model.eta_dot(q, q_dot), (n,))}
    bad_shapes = [f"{name} has shape {np.shape(val)}, expected {shape}"
                  for name, (val, shape) in shapes.items() if np.shape(val) != shape]
    if bad_shapes:
        return ModelCheckReport(False, {}, bad_shapes, tolerance)

    J, S, eta, M, B = model.J(q), model.S(q), model.eta(q), model.M(q), model.B(q)
    scale = 1.0 + float(np.max(np.abs(q)))
    record("J^T S = 0", np.max(np.abs(J.T @ S)), tolerance)
    record("J^T eta = A", np.max(np.abs(J.T @ eta - model.A(q))), tolerance * scale)
    record("rank J = m", abs(np.linalg.matrix_rank(J) - m), 0)
    record("rank S = n - m", abs(np.linalg.matrix_rank(S) - k), 0)
    record("rank B = r", abs(np.linalg.matrix_rank(B) - r), 0)
    record("M symmetric", np.max(np.abs(M - M.T)), tolerance)
    record("M positive definite", 0.0 if np.min(np.linalg.eigvalsh(0.5 * (M + M.T))) > 0 else 1.0, 0)
    record("S1 S = I", np.max(np.abs(model.S1(q) @ S - np.eye(k))), tolerance)

    h = 1e-6
    fd_S = (model.S(q + h * q_dot) - model.S(q - h * q_dot)) / (2 * h)
    fd_eta = (model.eta(q + h * q_dot) - model.eta(q - h * q_dot)) / (2 * h)
    record("S_dot = dS/dt along q_dot", np.max(np.abs(model.S_dot(q, q_dot) - fd_S)), 1e-6 * scale)
    record("eta_dot = d eta/dt along q_dot", np.max(np.abs(model.eta_dot(q, q_dot) - fd_eta)), 1e-6 * scale)

    # Component closed forms against the generic matrix formulas.
    z_dot = rng.normal(size=k)
    z_ddot = rng.normal(size=k)
    tau = rng.normal(size=r)
    adm = S @ z_dot + eta
    generic = ConstrainedModel
    record("kinematics closed form", np.max(np.abs(np.asarray(model.kinematics(q.tolist(), z_dot.tolist())) - adm)),
           tolerance * scale)
    got = model.reduced_terms(q.tolist(), adm.tolist())
    ref = generic.reduced_terms(model, q, adm)
    for name, a, b in zip(("M1", "V1", "G1", "B1"), got, ref):
        record(f"reduced_terms {name} closed form", np.max(np.abs(np.asarray(a, float) - np.asarray(b, float))),
               tolerance * scale)
    qd_a, zdd_a = model.reduced_rhs(q.tolist(), z_dot.tolist(), tau.tolist())
    qd_b, zdd_b = generic.reduced_rhs(model, q, z_dot, tau)
    record("reduced_rhs closed form", max(np.max(np.abs(np.subtract(qd_a, qd_b))),
                                          np.max(np.abs(np.subtract(zdd_a, zdd_b)))), tolerance * scale)
    lam_a = model.multiplier(q.tolist(), z_dot.tolist(), z_ddot.tolist(), tau.tolist())
    lam_b = generic.multiplier(model, q, z_dot, z_ddot, tau)
    record("multiplier closed form", np.max(np.abs(np.subtract(lam_a, lam_b))), tolerance * scale * 10)
    res = model.constraint_residual(q.tolist(), adm.tolist())
    record("constraint residual of S z' + eta", np.max(np.abs(res)), tolerance * scale)
    # The multiplier must make the full equation (1) hold along the reduced motion.
    q_ddot = S @ zdd_b + model.S_dot(q, adm) @ z_dot + model.eta_dot(q, adm)
    lam_dyn = np.asarray(model.multiplier(q.tolist(), z_dot.tolist(), list(zdd_b), tau.tolist()))
    eq1 = M @ q_ddot + model.V(q, adm) @ adm + model.G(q) - J @ lam_dyn - B @ tau
    record("eq. (1) holds with the reduced z'' and lambda", np.max(np.abs(eq1)), 1e-8 * scale)
    return ModelCheckReport(not failures, errors, failures, tolerance)
