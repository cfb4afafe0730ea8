"""The offline closed loop (the sampling convention of docs/architecture.md), its Timeseries and
summary.  For k = 0 .. K-1, t_k = k Ts:  s_k = plant.state;  r_k = reference(t_k);
tau_k = controller.update(s_k, r_k).tau;  plant.advance(tau_k, Ts)."""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from .errors import AffineNHError, InvalidInputError
from .reference import ReferenceGrid, desired_path
from .resources import check_run_size

#: Fields every Timeseries has (the contents of timeseries.npz), rows aligned on t.
REQUIRED_FIELDS = ("t", "q", "q_d", "z", "z_d", "e1", "e1_dot", "tau", "theta_hat", "multiplier",
                   "multiplier_error", "constraint_residual")
#: Extra signals the offline loop also records (a Timeseries rebuilt from a bag may lack them).
OPTIONAL_FIELDS = ("q_dot", "z_dot", "e2", "mu", "multiplier_command", "multiplier_d", "tau_saturated",
                   "adaptation_frozen")

SUMMARY_KEYS = ("scenario", "duration_s", "control_rate_hz", "samples", "e1_norm_initial", "e1_norm_at_10s",
                "e1_norm_final", "e1_norm_final_median_1s", "e1_dot_norm_final", "theta_hat_final", "theta_hat_max", "tau_max_abs",
                "e_lambda_max_abs", "constraint_residual_max_abs", "wall_time_s")


@dataclass
class Timeseries:
    """K rows of a run: t (K,), q, q_d (K, n), z, z_d, e1, e1_dot (K, n-m), tau (K, r),
    theta_hat (K,), multiplier, multiplier_error, constraint_residual (K, m); optional extras."""

    t: np.ndarray
    q: np.ndarray
    q_d: np.ndarray
    z: np.ndarray
    z_d: np.ndarray
    e1: np.ndarray
    e1_dot: np.ndarray
    tau: np.ndarray
    theta_hat: np.ndarray
    multiplier: np.ndarray
    multiplier_error: np.ndarray
    constraint_residual: np.ndarray
    q_dot: Optional[np.ndarray] = None
    z_dot: Optional[np.ndarray] = None
    e2: Optional[np.ndarray] = None
    mu: Optional[np.ndarray] = None
    multiplier_command: Optional[np.ndarray] = None
    multiplier_d: Optional[np.ndarray] = None
    tau_saturated: Optional[np.ndarray] = None       # (K,) 1.0 where controller.tau_limit clipped tau
    adaptation_frozen: Optional[np.ndarray] = None   # (K,) 1.0 where the dead zone held Theta_hat
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        K = None
        for name in REQUIRED_FIELDS + OPTIONAL_FIELDS:
            v = getattr(self, name)
            if v is None:
                continue
            v = np.asarray(v, dtype=float)
            if name in ("t", "theta_hat", "tau_saturated", "adaptation_frozen"):
                v = v.reshape(-1)
            elif v.ndim == 1:
                v = v.reshape(-1, 1)
            setattr(self, name, v)
            if K is None:
                K = v.shape[0]
            elif v.shape[0] != K:
                raise InvalidInputError(f"Timeseries.{name}: has {v.shape[0]} rows, expected {K} (rows of t)")

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def e1_norm(self) -> np.ndarray:
        return np.linalg.norm(self.e1, axis=1)

    @property
    def e1_dot_norm(self) -> np.ndarray:
        return np.linalg.norm(self.e1_dot, axis=1)

    def save_npz(self, path) -> Path:
        """Write every present field (and meta as JSON) to an .npz file."""
        path = Path(path)
        arrays = {name: getattr(self, name) for name in REQUIRED_FIELDS + OPTIONAL_FIELDS
                  if getattr(self, name) is not None}
        arrays["meta_json"] = np.array(json.dumps(self.meta))
        from .outputs import writing
        with writing(path):   # disk full: WriteError naming the file, no truncated .npz left
            np.savez_compressed(path, **arrays)
        return path

    @classmethod
    def load_npz(cls, path) -> "Timeseries":
        """Read a file written by save_npz; a missing required field is an InvalidInputError naming it."""
        try:
            data = np.load(Path(path), allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InvalidInputError(f"timeseries file {path}: cannot be read: {exc}") from None
        with data:
            missing = [name for name in REQUIRED_FIELDS if name not in data.files]
            if missing:
                raise InvalidInputError(f"timeseries file {path}: missing field(s) {missing}")
            kwargs = {name: data[name] for name in REQUIRED_FIELDS + OPTIONAL_FIELDS if name in data.files}
            meta = json.loads(str(data["meta_json"])) if "meta_json" in data.files else {}
        return cls(meta=meta, **kwargs)

    def head(self, rows: int) -> "Timeseries":
        """The first `rows` rows (used for partial runs)."""
        kw = {name: (None if getattr(self, name) is None else getattr(self, name)[:rows])
              for name in REQUIRED_FIELDS + OPTIONAL_FIELDS}
        return Timeseries(meta=dict(self.meta), **kw)


ProgressCallback = Callable[[int, int], None]


def simulate(plant, controller, reference, samples: int, control_period: float, q_d0=None,
             progress: ProgressCallback | None = None, progress_every: int | None = None,
             actuation=None, noise=None) -> Timeseries:
    """Run the sampling convention with these objects for `samples` periods (t_k = t0 + k Ts).

    `actuation` (real_loop.Actuation) turns each tau into the plant's delayed, saturated, lagged
    input; `noise` (real_loop.MeasurementNoise) gives the controller noisy q, q' and the z, z'
    recovered from them.  The rows hold the true state and the controller's signals.

    `progress(k, samples)` is called every `progress_every` steps (default: 1 % of the run)
    and at the end.  A controller or plant error (e.g. SingularInputMatrixError) stops the run:
    the same exception propagates, its message prefixed with the time and step, with the
    attributes `.partial` (the Timeseries of the rows recorded so far), `.step` and `.t`."""
    K = int(samples)
    if K < 1:
        raise InvalidInputError(f"samples: must be >= 1, got {samples}")
    Ts = float(control_period)
    model = plant.model
    grid = ReferenceGrid(model, reference, None, Ts, K, plant.t)  # the blocks trajectory_node evaluates too
    t_blocks, zd_blocks, lam_blocks = [], [], []
    blocks = []  # rows as arrays, a grid block at a time (Python lists cost ~3 kB a row, arrays ~0.25 kB)
    rows_q, rows_qd, rows_z, rows_zd, rows_lam, rows_res, rows_ctrl = [], [], [], [], [], [], []
    step = progress_every or max(1, K // 100)
    update, advance = controller._update, plant._advance
    k = 0
    try:
        for b in range(grid.blocks):
            ref = grid.block(b)
            t_blocks.append(ref.t); zd_blocks.append(ref.z_d); lam_blocks.append(ref.multiplier_d)
            k0, k1 = ref.k0, ref.k0 + len(ref.t)
            zd_l, zd1_l, zd2_l, lam_l = ref.z_d.tolist(), ref.z_d_dot.tolist(), ref.z_d_ddot.tolist(), \
                ref.multiplier_d.tolist()
            for k in range(k0, k1):
                j = k - k0
                q, q_dot, z, z_dot, lam = plant._q, plant._q_dot, plant._z, plant._z_dot, plant._multiplier
                if noise is None:
                    out = update(q, q_dot, z, z_dot, lam, zd_l[j], zd1_l[j], zd2_l[j], lam_l[j])
                else:
                    out = update(*noise.measure(q, q_dot), lam, zd_l[j], zd1_l[j], zd2_l[j], lam_l[j])
                rows_q.append(q); rows_qd.append(q_dot); rows_z.append(z); rows_zd.append(z_dot)
                rows_lam.append(lam); rows_res.append(plant._residual)
                rows_ctrl.append(out)
                if actuation is None:
                    advance(out[0], Ts)
                else:
                    for tau_applied, steps in actuation.schedule(out[0]):
                        advance(tau_applied, steps * actuation.h)
                if progress is not None and (k + 1) % step == 0:
                    progress(k + 1, K)
            _flush(blocks, rows_q, rows_qd, rows_z, rows_zd, rows_lam, rows_res, rows_ctrl)
        k = K
    except AffineNHError as exc:
        _flush(blocks, rows_q, rows_qd, rows_z, rows_zd, rows_lam, rows_res, rows_ctrl)
        rows = sum(len(b[0]) for b in blocks)
        t, zd, lam_d = (np.concatenate(b) for b in (t_blocks, zd_blocks, lam_blocks))
        partial = _assemble(model, reference, t[:rows], zd[:rows], lam_d[:rows], q_d0, blocks)
        t_k = float(grid.t0 + Ts * k)
        exc.args = (f"run stopped at t = {t_k:.6g} s (step {k}): {exc}",) + tuple(exc.args[1:])
        exc.partial, exc.step, exc.t = partial, k, t_k
        raise
    t, zd, lam_d = (np.concatenate(b) for b in (t_blocks, zd_blocks, lam_blocks))
    if progress is not None and K % step != 0:
        progress(K, K)
    return _assemble(model, reference, t, zd, lam_d, q_d0, blocks)


def _flush(blocks, *rows):
    """Append the rows so far as arrays [q, q_dot, z, z_dot, lambda, residual, tau, e1, e1_dot, e2, mu,
    theta_hat, e_lambda, lambda_c, saturated, frozen] to `blocks` and empty the row lists."""
    rows_ctrl = rows[-1]
    if not rows_ctrl:
        return
    cols = list(zip(*rows_ctrl))  # tau, e1, e1_dot, e2, mu, theta_hat, e_lam, lam_c, cond, saturated, frozen
    blocks.append([np.array(r) for r in rows[:-1]] + [np.array(c) for c in cols[:8]]
                  + [np.array(c, dtype=float) for c in cols[9:11]])
    for r in rows:
        r.clear()


def _assemble(model, reference, t, zd, lam_d, q_d0, blocks):
    K = sum(len(b[0]) for b in blocks)
    n, k, m, r = model.n, model.k, model.m, model.r
    if K == 0:
        empty = lambda c: np.zeros((0, c))  # noqa: E731
        return Timeseries(np.zeros(0), empty(n), empty(n), empty(k), empty(k), empty(k), empty(k), empty(r),
                          np.zeros(0), empty(m), empty(m), empty(m))
    q_d = desired_path(model, reference, q_d0, t) if q_d0 is not None else np.full((K, n), np.nan)
    (q, q_dot, z, z_dot, lam, res, tau, e1, e1_dot, e2, mu, theta_hat, e_lam, lam_c, saturated, frozen) = (
        np.concatenate([b[i] for b in blocks]) for i in range(16))
    return Timeseries(
        t=t, q=q, q_d=q_d, z=z, z_d=zd, e1=e1, e1_dot=e1_dot, tau=tau, theta_hat=theta_hat,
        multiplier=lam, multiplier_error=e_lam, constraint_residual=res, q_dot=q_dot, z_dot=z_dot,
        e2=e2, mu=mu, multiplier_command=lam_c, multiplier_d=lam_d, tau_saturated=saturated,
        adaptation_frozen=frozen,
        meta={"system": model.name, "coordinate_names": list(model.coordinate_names),
              "z_names": list(model.z_names), "input_names": list(model.input_names), "model": model.describe(),
              **({"pose_coordinates": list(model.pose_coordinates)} if getattr(model, "pose_coordinates", None)
                 else {})})


def run_closed_loop(config, progress: ProgressCallback | None = None) -> Timeseries:
    """Run the configuration offline (RunConfig from affine_nh_core.config) and return the Timeseries."""
    from .config import build_controller, build_model, build_nominal_model, build_plant, build_reference
    config.validate()
    check_run_size(config, "offline")
    plant = build_plant(config, build_model(config))
    controller = build_controller(config, build_nominal_model(config))
    reference = build_reference(config)
    from .real_loop import build_actuation, build_noise
    actuation = build_actuation(config, plant.model.r)
    noise = build_noise(config, plant.model)
    ts = simulate(plant, controller, reference, config.samples, config.control_period,
                  q_d0=config.reference.q_d0, progress=progress,
                  actuation=None if actuation.identity else actuation, noise=None if noise.identity else noise)
    ts.meta.update({"scenario": config.scenario, "control_rate_hz": config.run.control_rate_hz,
                    "duration_s": config.run.duration})
    return ts


def final_second_rows(control_rate_hz: float) -> int:
    """Rows of the final second of a run (for e1_norm_final_median_1s): round(rate), at least 1."""
    return max(1, int(round(control_rate_hz))) if math.isfinite(control_rate_hz) else 1


def summarize(ts: Timeseries, scenario: str, wall_time_s: float, control_rate_hz: float | None = None,
              duration_s: float | None = None) -> dict:
    """The summary.json dict (exactly SUMMARY_KEYS): norms at 0 s, nearest 10 s (None for a run shorter
    than 10 s) and the last row, the median |e1| over the final second (final_second_rows, robust to one
    odd last sample), maxima over the run.  `samples` is the row count K (an int); every other number is a float."""
    K = len(ts)
    if K == 0:
        raise InvalidInputError("timeseries: has no rows to summarize")
    t = ts.t
    if control_rate_hz is None:
        # from the stamps (rounded to 9 significant digits: stamps of a bag carry ns rounding)
        control_rate_hz = ts.meta.get("control_rate_hz") or (
            float(f"{(K - 1) / float(t[-1] - t[0]):.9g}") if K > 1 and t[-1] > t[0] else float("nan"))
    if duration_s is None:
        duration_s = ts.meta.get("duration_s") or K / float(control_rate_hz)
    e1n, e1dn = ts.e1_norm, ts.e1_dot_norm
    i10 = int(np.argmin(np.abs(t - (t[0] + 10.0))))
    reaches_10s = K > 1 and t[-1] - t[0] >= 10.0 - 0.5 * (t[-1] - t[0]) / (K - 1)   # within half a period
    summary = {
        "scenario": str(scenario),
        "duration_s": float(duration_s),
        "control_rate_hz": float(control_rate_hz),
        "samples": int(K),
        "e1_norm_initial": float(e1n[0]),
        "e1_norm_at_10s": float(e1n[i10]) if reaches_10s else None,
        "e1_norm_final": float(e1n[-1]),
        "e1_norm_final_median_1s": float(np.median(e1n[-final_second_rows(control_rate_hz):])),
        "e1_dot_norm_final": float(e1dn[-1]),
        "theta_hat_final": float(ts.theta_hat[-1]),
        "theta_hat_max": float(np.max(ts.theta_hat)),
        "tau_max_abs": [float(v) for v in np.max(np.abs(ts.tau), axis=0)],
        "e_lambda_max_abs": float(np.max(np.abs(ts.multiplier_error))),
        "constraint_residual_max_abs": float(np.max(np.abs(ts.constraint_residual))),
        "wall_time_s": float(wall_time_s),
    }
    assert tuple(summary) == SUMMARY_KEYS
    return summary
