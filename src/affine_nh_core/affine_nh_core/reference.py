"""Desired motions z_d(t) with derivatives up to the third, the desired multiplier lambda_d, and
the desired configuration path q_d obtained by integrating the kinematics (7) along z_d."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ._validate import as_scalar, as_vector
from .errors import InvalidInputError, format_vector


@dataclass(frozen=True)
class ReferenceSample:
    """z_d(t), z_d'(t), z_d''(t), z_d'''(t) (each n - m) and lambda_d(t) (m)."""

    z_d: np.ndarray
    z_d_dot: np.ndarray
    z_d_ddot: np.ndarray
    z_d_dddot: np.ndarray
    multiplier_d: np.ndarray


class Reference:
    """Base class: subclasses implement `evaluate(t_array)` returning arrays of shape (K, k) and (K, m)."""

    k: int = 0
    m: int = 0

    def evaluate(self, t: np.ndarray):
        """(z_d, z_d_dot, z_d_ddot, z_d_dddot, multiplier_d) at the times t (shape (K,))."""
        raise NotImplementedError

    def sample(self, t: float) -> ReferenceSample:
        t = as_scalar("t", t)
        zd, zd1, zd2, zd3, lam = self.evaluate(np.array([t]))
        return ReferenceSample(zd[0], zd1[0], zd2[0], zd3[0], lam[0])

    def __call__(self, t: float) -> ReferenceSample:
        return self.sample(t)


def _vec(name, value, length=None):
    return as_vector(name, value, length)


class Sinusoid(Reference):
    """z_d = offset + slope t + amplitude sin(omega t + phase), per component."""

    def __init__(self, offset, amplitude, omega, phase=None, slope=None, multiplier_d=(0.0,)):
        self.offset = _vec("reference.offset", offset)
        self.k = self.offset.shape[0]
        self.amplitude = _vec("reference.amplitude", amplitude, self.k)
        self.omega = _vec("reference.omega", omega, self.k)
        self.phase = _vec("reference.phase", np.zeros(self.k) if phase is None else phase, self.k)
        self.slope = _vec("reference.slope", np.zeros(self.k) if slope is None else slope, self.k)
        self.multiplier_d = _vec("reference.multiplier_d", multiplier_d)
        self.m = self.multiplier_d.shape[0]

    def evaluate(self, t):
        t = np.asarray(t, float)[:, None]
        a, w = self.amplitude, self.omega
        arg = w * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        zd = self.offset + self.slope * t + a * s
        zd1 = self.slope + a * w * c + 0.0 * t
        zd2 = -a * w ** 2 * s
        zd3 = -a * w ** 3 * c
        lam = np.broadcast_to(self.multiplier_d, (t.shape[0], self.m)).copy()
        return zd, zd1, zd2, zd3, lam


class PaperSinusoid(Sinusoid):
    """Section 4: z_d = [sqrt(2) sin t + 2, pi/4], lambda_d = 5."""

    def __init__(self, multiplier_d=(5.0,)):
        super().__init__(offset=[2.0, math.pi / 4.0], amplitude=[math.sqrt(2.0), 0.0], omega=[1.0, 1.0],
                         phase=[0.0, 0.0], slope=[0.0, 0.0], multiplier_d=multiplier_d)


class ConstantReference(Reference):
    """z_d constant (derivatives zero)."""

    def __init__(self, z_d, multiplier_d=(0.0,)):
        self.z_d = _vec("reference.z_d", z_d)
        self.k = self.z_d.shape[0]
        self.multiplier_d = _vec("reference.multiplier_d", multiplier_d)
        self.m = self.multiplier_d.shape[0]

    def evaluate(self, t):
        K = np.asarray(t, float).shape[0]
        zero = np.zeros((K, self.k))
        return (np.broadcast_to(self.z_d, (K, self.k)).copy(), zero, zero.copy(), zero.copy(),
                np.broadcast_to(self.multiplier_d, (K, self.m)).copy())


class QuinticPointToPoint(Reference):
    """Rest-to-rest move from z_start (t <= t_start) to z_end (t >= t_end) along the quintic
    s(u) = 10 u^3 - 15 u^4 + 6 u^5, u = (t - t_start)/(t_end - t_start) (zero velocity and
    acceleration at both ends; the minimum-jerk profile)."""

    def __init__(self, z_start, z_end, t_start: float, t_end: float, multiplier_d=(0.0,)):
        self.z_start = _vec("reference.z_start", z_start)
        self.k = self.z_start.shape[0]
        self.z_end = _vec("reference.z_end", z_end, self.k)
        self.t_start = as_scalar("reference.t_start", t_start)
        self.t_end = as_scalar("reference.t_end", t_end)
        if not self.t_end > self.t_start:
            raise InvalidInputError(f"reference.t_end: must be > reference.t_start ({self.t_start}), got {self.t_end}")
        self.multiplier_d = _vec("reference.multiplier_d", multiplier_d)
        self.m = self.multiplier_d.shape[0]

    def evaluate(self, t):
        t = np.asarray(t, float)
        T = self.t_end - self.t_start
        u = np.clip((t - self.t_start) / T, 0.0, 1.0)[:, None]
        inside = ((t > self.t_start) & (t < self.t_end))[:, None]
        s = u ** 3 * (10.0 - 15.0 * u + 6.0 * u ** 2)
        s1 = np.where(inside, 30.0 * u ** 2 * (1.0 - u) ** 2 / T, 0.0)
        s2 = np.where(inside, 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / T ** 2, 0.0)
        s3 = np.where(inside, 60.0 * (1.0 - 6.0 * u + 6.0 * u ** 2) / T ** 3, 0.0)
        d = self.z_end - self.z_start
        K = t.shape[0]
        return (self.z_start + d * s, d * s1, d * s2, d * s3,
                np.broadcast_to(self.multiplier_d, (K, self.m)).copy())


class FunctionReference(Reference):
    """A user-defined reference from callables of t (each returning a k-vector; multiplier_d an
    m-vector or a constant).  The derivatives are checked against finite differences on
    `check_times` when constructed; an inconsistent derivative raises InvalidInputError naming it.
    Without z_d_dddot, it is the central difference of z_d_ddot (step DDDOT_STEP), never NaN."""

    DDDOT_STEP = 1e-4

    def __init__(self, z_d: Callable, z_d_dot: Callable, z_d_ddot: Callable, z_d_dddot: Callable | None = None,
                 multiplier_d=(0.0,), check_times: Sequence[float] | None = None, rtol: float = 1e-4):
        self._f = (z_d, z_d_dot, z_d_ddot, z_d_dddot)
        self.k = _vec("z_d(0)", z_d(0.0)).shape[0]
        self._lam = multiplier_d
        lam0 = multiplier_d(0.0) if callable(multiplier_d) else multiplier_d
        self.m = _vec("multiplier_d", lam0).shape[0]
        check_reference(self, np.linspace(0.0, 10.0, 41) if check_times is None else check_times, rtol=rtol)

    def evaluate(self, t):
        t = np.asarray(t, float)
        names = ("z_d", "z_d_dot", "z_d_ddot", "z_d_dddot")
        out = []
        for name, f in zip(names, self._f):
            if f is None:  # z_d_dddot not supplied
                f2, h = self._f[2], self.DDDOT_STEP
                out.append(np.array([(_vec(f"reference z_d_ddot({ti + h:.6g})", f2(float(ti) + h), self.k)
                                      - _vec(f"reference z_d_ddot({ti - h:.6g})", f2(float(ti) - h), self.k))
                                     / (2.0 * h) for ti in t]))
                continue
            out.append(np.array([_vec(f"reference {name}({ti:.6g})", f(float(ti)), self.k) for ti in t]))
        lam = self._lam
        out.append(np.array([_vec("multiplier_d", lam(float(ti)) if callable(lam) else lam, self.m) for ti in t]))
        return tuple(out)


def check_reference(ref: Reference, times, h: float = 1e-4, rtol: float = 1e-4) -> None:
    """Raise InvalidInputError naming the derivative that disagrees with a central finite
    difference of the one below it (z_d_dot vs z_d, z_d_ddot vs z_d_dot, z_d_dddot vs z_d_ddot),
    or any non-finite value."""
    times = np.asarray(times, float)
    names = ("z_d", "z_d_dot", "z_d_ddot", "z_d_dddot")
    at = ref.evaluate(times)
    plus = ref.evaluate(times + h)
    minus = ref.evaluate(times - h)
    for i, name in enumerate(names):
        vals = at[i]
        if not np.all(np.isfinite(vals)):
            j = int(np.argwhere(~np.isfinite(vals))[0, 0])
            raise InvalidInputError(f"reference {name}: non-finite at t={times[j]:.6g}: {format_vector(vals[j])}")
    for i in range(1, 4):
        fd = (plus[i - 1] - minus[i - 1]) / (2.0 * h)
        scale = 1.0 + np.abs(fd) + np.abs(at[i]) + np.abs(at[i - 1])
        err = np.abs(fd - at[i]) / scale
        if np.max(err) > rtol:
            j, c = np.unravel_index(int(np.argmax(err)), err.shape)
            raise InvalidInputError(
                f"reference {names[i]} is inconsistent with the derivative of {names[i - 1]} at t={times[j]:.6g} "
                f"(component {c}): given {at[i][j, c]:.6g}, finite difference {fd[j, c]:.6g}")
    if not np.all(np.isfinite(at[4])):
        raise InvalidInputError(f"reference multiplier_d: non-finite value {format_vector(at[4][0])}")


#: Samples per block of ReferenceGrid and desired_path: both evaluate the reference on the same blocks,
#: so the offline loop and trajectory_node get bit-identical values, with memory bounded by a block.
GRID_BLOCK = 10000


def _q_d_block(model, ref: "Reference", q: list, t_ext: np.ndarray, zd1: list, zd1_next) -> tuple[list, list]:
    """RK4 of q_d' = S(q_d) z_d' + eta(q_d) (eq. 7) through one block.  t_ext: the block's times, plus the
    next block's first time when there is one (z_d' there is zd1_next).  Returns (rows, q_d after the block)."""
    h = np.diff(t_ext)
    if np.any(h <= 0):
        raise InvalidInputError("times: must be strictly increasing")
    zmid = ref.evaluate(t_ext[:-1] + 0.5 * h)[1].tolist() if h.shape[0] else []
    zd1_end = list(zd1[1:]) + ([list(zd1_next)] if zd1_next is not None else [])
    kin, rn = model.kinematics, range(model.n)
    rows = []
    for j, hj in enumerate(h.tolist()):
        rows.append(q)
        a = kin(q, zd1[j])
        b = kin([q[i] + 0.5 * hj * a[i] for i in rn], zmid[j])
        c = kin([q[i] + 0.5 * hj * b[i] for i in rn], zmid[j])
        d = kin([q[i] + hj * c[i] for i in rn], zd1_end[j])
        q = [q[i] + hj / 6.0 * (a[i] + 2.0 * (b[i] + c[i]) + d[i]) for i in rn]
    if len(rows) < len(zd1):  # the last block: its last row ends the path
        rows.append(q)
    return rows, q


def desired_path(model, ref: Reference, q_d0, times) -> np.ndarray:
    """q_d on `times` (shape (K, n)): RK4 of eq. (7) from q_d0, block by block (GRID_BLOCK rows)."""
    q = as_vector("q_d0", q_d0, model.n).tolist()
    times = np.asarray(times, float)
    K = times.shape[0]
    out = np.empty((K, model.n))
    zd1_next = ref.evaluate(times[:GRID_BLOCK])[1].tolist() if K else []
    for b0 in range(0, K, GRID_BLOCK):
        b1 = min(K, b0 + GRID_BLOCK)
        zd1 = zd1_next
        zd1_next = ref.evaluate(times[b1:b1 + GRID_BLOCK])[1].tolist() if b1 < K else None
        rows, q = _q_d_block(model, ref, q, times[b0:b1 + 1], zd1, zd1_next[0] if zd1_next else None)
        out[b0:b1] = rows
    return out


@dataclass(frozen=True)
class GridBlock:
    """Rows k0 .. k0 + len(t) - 1 of the control grid: t, z_d and its derivatives, multiplier_d, q_d."""

    k0: int
    t: np.ndarray
    z_d: np.ndarray
    z_d_dot: np.ndarray
    z_d_ddot: np.ndarray
    z_d_dddot: np.ndarray
    multiplier_d: np.ndarray
    q_d: np.ndarray | None


class ReferenceGrid:
    """The reference (and q_d of eq. 7 from q_d0, unless None) on t_k = t0 + k Ts, k < samples, computed
    on demand one GRID_BLOCK at a time: memory stays bounded whatever the length of the run."""

    CACHED_BLOCKS = 3

    def __init__(self, model, reference: Reference, q_d0, period: float, samples: int, t0: float = 0.0):
        self.model, self.reference, self.period, self.samples, self.t0 = model, reference, period, int(samples), t0
        self.q_d0 = None if q_d0 is None else as_vector("q_d0", q_d0, model.n).tolist()
        self.blocks = int(math.ceil(self.samples / GRID_BLOCK))
        self._evaluated: dict[int, tuple] = {}   # block -> (t, evaluate(t)), the last CACHED_BLOCKS
        self._q_d_start = {0: self.q_d0}           # block -> q_d at its first row (integration carried on)
        self._cache: dict[int, GridBlock] = {}

    def times(self, j: int) -> np.ndarray:
        k0 = j * GRID_BLOCK
        return self.t0 + self.period * np.arange(k0, min(self.samples, k0 + GRID_BLOCK))

    def _evaluate(self, j: int) -> tuple:
        if j not in self._evaluated:
            t = self.times(j)
            self._evaluated[j] = (t, self.reference.evaluate(t))
            self._forget(self._evaluated, j)
        return self._evaluated[j]

    def _forget(self, cache: dict, keep: int) -> None:
        for old in sorted(cache, key=lambda b: abs(b - keep))[self.CACHED_BLOCKS:]:
            del cache[old]

    def block(self, j: int) -> GridBlock:
        """Block j (rows j GRID_BLOCK ...); q_d is integrated forward from the last block computed."""
        if not 0 <= j < self.blocks:
            raise InvalidInputError(f"reference grid: block {j} outside 0 .. {self.blocks - 1}")
        if j not in self._cache:
            t, (zd, zd1, zd2, zd3, lam) = self._evaluate(j)
            q_d = None if self.q_d0 is None else np.array(self._q_d_rows(j, t, zd1))
            self._cache[j] = GridBlock(j * GRID_BLOCK, t, zd, zd1, zd2, zd3, lam, q_d)
            self._forget(self._cache, j)
        return self._cache[j]

    def _q_d_rows(self, j: int, t: np.ndarray, zd1: np.ndarray) -> list:
        start = max(b for b in self._q_d_start if b <= j)
        q, rows = self._q_d_start[start], None
        for b in range(start, j + 1):
            tb, values = (t, (None, zd1)) if b == j else self._evaluate(b)
            last = b == self.blocks - 1
            t_next = None if last else self._evaluate(b + 1)
            t_ext = tb if last else np.append(tb, t_next[0][0])
            rows, q = _q_d_block(self.model, self.reference, q, t_ext, values[1].tolist(),
                                 None if last else t_next[1][1][0].tolist())
            if not last:
                self._q_d_start[b + 1] = q
        for old in [b for b in self._q_d_start if b not in (0, j, j + 1)]:
            del self._q_d_start[old]
        return rows

    def row(self, k: int) -> tuple[ReferenceSample, np.ndarray | None]:
        """The reference sample and q_d (or None) at t_k."""
        b = self.block(k // GRID_BLOCK)
        i = k - b.k0
        return (ReferenceSample(b.z_d[i], b.z_d_dot[i], b.z_d_ddot[i], b.z_d_dddot[i], b.multiplier_d[i]),
                None if b.q_d is None else b.q_d[i])
