"""The closed loop for N parameter sets at once, vectorised over runs (numpy arrays of shape (N,)).

Same equations, same sampling convention and same discretisation as closed_loop.simulate with
ConstrainedPlant (RK4) and AdaptiveController (with its RobustOptions and the real loop of
real_loop.py); the payload (m0, I0), the initial state (q0, z0, z_dot0), the actuation delay (s)
and the boundary layer phi vary per run.  Each run gets a summary with the keys of closed_loop.summarize
plus `run`, `parameters` and `error` (None, or why the run stopped: singular S^T B, divergence).
"""
from __future__ import annotations

import time
from typing import Callable, Mapping

import numpy as np

from .closed_loop import SUMMARY_KEYS, final_second_rows
from .config import RunConfig, build_gains, build_model, build_nominal_model, build_reference
from .errors import InvalidInputError, format_vector
from .config import build_robust_options
from .controller import ArrayOps, anti_windup, integrals_step, robust_integrals_step, saturate
from .plant import check_z_from_q, rk4_substeps, substeps
from .real_loop import build_actuation, build_noise
from .resources import check_run_size
from .system_file import GeneratedModel

BATCH_PARAMETERS = ("m0", "I0", "q0", "z0", "z_dot0", "actuation_delay", "boundary_layer")


def sample_parameters(config: RunConfig, n_runs: int, ranges: Mapping[str, tuple], seed: int = 0) -> dict:
    """Draw n_runs parameter sets uniformly: ranges {"m0": (lo, hi), "z0": ([lo..], [hi..]), ...}.

    Keys not in `ranges` take the configuration's value.  The heading z0[1] follows q0[2] (the
    two describe the same angle) unless both are sampled consistently by the caller."""
    rng = np.random.default_rng(seed)
    out = {}
    for key, (lo, hi) in ranges.items():
        if key not in BATCH_PARAMETERS:
            raise InvalidInputError(f"ranges: unknown parameter {key!r} (known: {BATCH_PARAMETERS})")
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        shape = (n_runs,) + lo.shape
        out[key] = rng.uniform(lo, hi, size=shape)
    if "q0" in out and "z0" not in out:
        z0 = np.tile(np.asarray(config.plant.z0, float), (n_runs, 1))
        z0[:, 1] = out["q0"][:, 2]
        out["z0"] = z0
    elif "z0" in out and "q0" not in out:
        q0 = np.tile(np.asarray(config.plant.q0, float), (n_runs, 1))
        q0[:, 2] = out["z0"][:, 1]
        out["q0"] = q0
    return out


def _file_parameters(model) -> dict:
    """The physical parameters of a system-file model (true values), {} for a built-in model."""
    return model.params() if isinstance(model, GeneratedModel) else {}


def _broadcast(config: RunConfig, parameters: Mapping[str, np.ndarray], model) -> tuple:
    sizes = {}
    file_params = _file_parameters(model)
    known = ("q0", "z0", "z_dot0", "actuation_delay", "boundary_layer") + tuple(file_params) if file_params \
        else BATCH_PARAMETERS
    for key, value in parameters.items():
        if key not in known:
            raise InvalidInputError(f"parameters: unknown key {key!r} (known: {known})")
        arr = np.asarray(value, float)
        if not np.all(np.isfinite(arr)):
            raise InvalidInputError(f"parameters.{key}: non-finite values")
        sizes[key] = arr.shape[0] if arr.ndim else 1
    N = max(sizes.values()) if sizes else 1
    if N < 1:
        raise InvalidInputError(f"parameters: no runs (every array is empty: {sorted(sizes)})")
    p = config.plant
    dims = {"m0": (), "I0": (), "q0": (model.n,), "z0": (model.k,), "z_dot0": (model.k,), "actuation_delay": (),
            "boundary_layer": (model.k,)}
    base = {"m0": p.m0, "I0": p.I0, "q0": p.q0, "z0": p.z0, "z_dot0": p.z_dot0,
            "actuation_delay": config.run.actuation_delay,
            "boundary_layer": build_robust_options(config).phi(model.k)}
    dims.update({name: () for name in file_params})   # a system file's parameters vary by name
    base.update(file_params)
    out = {}
    for key, shape in dims.items():
        arr = np.asarray(parameters.get(key, base[key]), float)
        if key == "boundary_layer" and arr.shape in ((), (N,)) and arr.shape != shape:  # one phi per run
            arr = np.repeat(np.broadcast_to(arr, (N,))[:, None], model.k, axis=1)
        if arr.shape == shape:
            arr = np.broadcast_to(arr, (N,) + shape).copy()
        if arr.shape != (N,) + shape:
            raise InvalidInputError(f"parameters.{key}: expected shape {(N,) + shape}, got {arr.shape}")
        out[key] = arr
    if np.any(out["m0"] < 0) or np.any(out["I0"] < 0):
        raise InvalidInputError("parameters.m0/I0: must be >= 0")
    if np.any(out["boundary_layer"] < 0):
        raise InvalidInputError("parameters.boundary_layer: must be >= 0 (0: sgn)")
    steps = out["actuation_delay"] / config.run.integrator_dt
    if np.any(out["actuation_delay"] < 0) or np.any(np.abs(steps - np.round(steps)) > 1e-6 * np.maximum(1.0, steps)):
        raise InvalidInputError(f"parameters.actuation_delay: must be >= 0 and whole numbers of run.integrator_dt="
                                f"{config.run.integrator_dt!r} s, got {out['actuation_delay'].tolist()}")
    for j in range(N):
        check_z_from_q("parameters.", out["q0"][j].tolist(), out["z0"][j].tolist(), model, f" (run {j})")
    return N, out


def _solve_runs(B1, rhs, N: int, cond_max: float):
    """cond(S^T B) and tau = (S^T B)^-1 rhs for each run, k x k (k != 2); a run whose S^T B is
    singular gets cond = inf (and is stopped by the caller)."""
    k = len(rhs)
    mats = np.empty((N, k, k))
    for i in range(k):
        for j in range(k):
            mats[:, i, j] = B1[i][j]
    vec = np.empty((N, k))
    for i in range(k):
        vec[:, i] = rhs[i]
    with np.errstate(all="ignore"):
        finite = np.all(np.isfinite(mats), axis=(1, 2))
        cond = np.full(N, np.inf)
        cond[finite] = np.linalg.cond(mats[finite])
    ok = cond <= cond_max
    mats[~ok] = np.eye(k)
    tau = np.linalg.solve(mats, vec[:, :, None])[:, :, 0]
    tau[~ok] = np.nan
    return cond, [tau[:, i] for i in range(k)]


def _inverse_runs(B1, N: int) -> list:
    """(S^T B)^-1 of each run as nested lists of (N,) arrays, k x k (k != 2; anti-windup needs it);
    a run whose S^T B is not finite or not invertible gets the identity (the caller stops it)."""
    k = len(B1)
    mats = np.empty((N, k, k))
    for i in range(k):
        for j in range(k):
            mats[:, i, j] = B1[i][j]
    with np.errstate(all="ignore"):
        bad = ~np.all(np.isfinite(mats), axis=(1, 2))
        mats[bad] = np.eye(k)
        bad |= np.linalg.matrix_rank(mats) < k
        mats[bad] = np.eye(k)
        inv = np.linalg.inv(mats)
    return [[inv[:, i, j] for j in range(k)] for i in range(k)]


def run_batch(config: RunConfig, parameters: Mapping[str, np.ndarray] | None = None,
              progress: Callable[[int, int], None] | None = None, traces: dict | None = None) -> list:
    """Run N closed loops at once; returns N summaries (see the module docstring).

    With measurement noise the controller sees the noisy measurements; the statistics are of the
    true state.  `traces`, when a dict, receives "t" (K,), "e1_norm", "theta_hat", "tau_saturated"
    and "adaptation_frozen" (K, N)."""
    config.validate()
    if config.plant.integrator != "rk4":
        raise InvalidInputError("plant.integrator: batch runs use the fixed-step rk4 integrator")
    model, nominal = build_model(config), build_nominal_model(config)
    reference = build_reference(config)
    N, par = _broadcast(config, parameters or {}, model)
    check_run_size(config, "batch", runs=N)
    n, k, m, r = model.n, model.k, model.m, model.r
    if not r == k:  # the controller inverts S^T B
        raise InvalidInputError(f"batch: needs a model with r = n - m, got r={r}, n-m={k}")
    pc, g = config.plant, config.controller
    p_true = {"mass": pc.m + par["m0"], "inertia": pc.I + par["I0"]}
    if _file_parameters(model):
        p_true = {name: par[name] for name in _file_parameters(model)}
    Ts = config.control_period
    K = config.samples
    n_sub = substeps(Ts, config.run.integrator_dt)
    h = Ts / n_sub
    a1 = g.alpha1
    cond_max = g.singularity_condition_max
    t = Ts * np.arange(K)
    i10 = int(np.argmin(np.abs(t - 10.0)))
    reaches_10s = K > 1 and t[-1] >= 10.0 - 0.5 * Ts
    tail_rows = final_second_rows(config.run.control_rate_hz)
    e1_tail = np.full((tail_rows, N), np.nan)   # |e1| of the last tail_rows rows of each run (a ring)
    zd_all, zd1_all, zd2_all, _, lam_d_all = reference.evaluate(t)
    rhs = model.reduced_rhs
    terms = nominal.reduced_terms
    mult = model.multiplier
    resid = model.constraint_residual

    q = [par["q0"][:, i].copy() for i in range(n)]
    z = [par["z0"][:, i].copy() for i in range(k)]
    zd = [par["z_dot0"][:, i].copy() for i in range(k)]
    tau = [np.zeros(N) for _ in range(r)]
    active = np.ones(N, dtype=bool)
    errors = [None] * N
    # controller state
    gains = build_gains(config)
    options = build_robust_options(config).validate(k, r, gains.theta_hat0, Ts)
    phi = [par["boundary_layer"][:, i] for i in range(k)]
    robust = options.active or bool(np.any(par["boundary_layer"]))
    limits = options.limits(r)
    limited = any(v != np.inf for v in limits)
    integrals = None
    # the real loop (real_loop.py): per-run delay in plant steps, vehicle limit and lag, noise
    actuation = build_actuation(config, r, runs=N, delays=np.round(par["actuation_delay"] / h).astype(int))
    actuation = None if actuation.identity else actuation
    noise = build_noise(config, model, runs=N, z0=[par["z0"][:, i] for i in range(k)])
    noise = None if noise.identity else noise
    if traces is not None:
        traces.update({"t": t, "e1_norm": np.zeros((K, N)), "theta_hat": np.zeros((K, N)),
                       "tau_saturated": np.zeros((K, N), dtype=bool), "adaptation_frozen": np.zeros((K, N), dtype=bool)})
    # running statistics
    e1_norm0 = e1_norm10 = e1_norm_last = e1d_norm_last = None
    theta_max = np.full(N, -np.inf)
    theta_last = np.zeros(N)
    tau_max = np.zeros((r, N))
    elam_max = np.zeros(N)
    res_max = np.zeros(N)
    samples = np.zeros(N, dtype=int)
    step = max(1, min(K // 100, 1000))   # (at most 1000 periods between calls: a long batch still reports)
    wall0 = time.perf_counter()
    with np.errstate(all="ignore"):
        for kk in range(K):
            # 1. plant outputs at t_k (multiplier with the held tau)
            q_dot, z_ddot = rhs(q, zd, tau, np, p_true)
            lam = mult(q, zd, z_ddot, tau, np, p_true)
            res = resid(q, q_dot, np, p_true)
            # 2. controller, eq. (11)-(13), (19), Remark 4, (15) projected
            zdk, zd1k, zd2k, lamdk = zd_all[kk], zd1_all[kk], zd2_all[kk], lam_d_all[kk]
            e1 = [zdk[i] - z[i] for i in range(k)]
            e1d = [zd1k[i] - zd[i] for i in range(k)]
            q_c, qd_c, z_c, zd_c = (q, q_dot, z, zd) if noise is None else noise.measure(q, q_dot, np)
            e1_c = [zdk[i] - z_c[i] for i in range(k)]
            e2 = [zd1k[i] - zd_c[i] + a1 * e1_c[i] for i in range(k)]
            if robust:
                integrals_new = robust_integrals_step(gains, options, phi, Ts, e2, integrals, ArrayOps)
            else:
                integrals_new = integrals_step(gains, Ts, e2, integrals, sign=np.sign)  # (19), Remark 4
            th, mu_new = integrals_new[0], integrals_new[1]
            M1, V1, G1, B1 = terms(q_c, qd_c, np)
            rhs_c = [sum(M1[i][j] * zd2k[j] + V1[i][j] * zd1k[j] for j in range(k)) + G1[i] + mu_new[i]
                     for i in range(k)]
            if k == 2:
                b11, b12, b21, b22 = B1[0][0], B1[0][1], B1[1][0], B1[1][1]
                det = b11 * b22 - b12 * b21
                fro2 = b11 * b11 + b12 * b12 + b21 * b21 + b22 * b22
                root = np.sqrt(np.maximum(fro2 * fro2 - 4.0 * det * det, 0.0))
                cond = np.sqrt((0.5 * (fro2 + root)) / (2.0 * det * det / (fro2 + root)))
                tau_new = [(b22 * rhs_c[0] - b12 * rhs_c[1]) / det, (b11 * rhs_c[1] - b21 * rhs_c[0]) / det]
            else:
                cond, tau_new = _solve_runs(B1, rhs_c, N, cond_max)
            saturated = np.zeros(N, dtype=bool)
            if limited:
                flags = saturate(tau_new, limits, ArrayOps)[1]
                saturated = np.logical_or.reduce(flags)
                if np.any(saturated):
                    B1_inverse = ([[b22 / det, -b12 / det], [-b21 / det, b11 / det]] if k == 2
                                  else _inverse_runs(B1, N))
                    mu_aw = anti_windup(mu_new, integrals_new[5], B1_inverse, tau_new, flags, ArrayOps)
                    rhs_c = [rhs_c[i] - mu_new[i] + mu_aw[i] for i in range(k)]
                    mu_new = mu_aw
                    integrals_new = (th, mu_new) + tuple(integrals_new[2:])
                    tau_new = ([(b22 * rhs_c[0] - b12 * rhs_c[1]) / det, (b11 * rhs_c[1] - b21 * rhs_c[0]) / det]
                               if k == 2 else [sum(B1_inverse[i][j] * rhs_c[j] for j in range(k)) for i in range(k)])
                tau_new = saturate(tau_new, limits, ArrayOps)[0]
            finite = np.ones(N, dtype=bool)  # as in the single run: state, q', lambda and tau all finite
            for v in (*tau_new, *q, *z, *zd, *q_dot, *lam):
                finite &= np.isfinite(v)
            bad = active & ~((cond <= cond_max) & finite)
            if np.any(bad):
                for j in np.flatnonzero(bad):
                    qj = [float(v[j]) for v in q]
                    if not (cond[j] <= cond_max):
                        errors[j] = (f"SingularInputMatrixError at t = {t[kk]:.6g} s (step {kk}): S(q)^T B(q) is "
                                     f"(near) singular at q={format_vector(qj)}: condition number {cond[j]:.3g}")
                    else:
                        errors[j] = f"diverged at t = {t[kk]:.6g} s (step {kk}): q={format_vector(qj)}"
                active &= ~bad
            # record row k (runs that stopped keep their statistics)
            e1n = np.sqrt(sum(v * v for v in e1))
            e1dn = np.sqrt(sum(v * v for v in e1d))
            if kk == 0:
                e1_norm0 = e1n.copy()
                e1_norm10 = e1n.copy()
                e1_norm_last, e1d_norm_last = e1n.copy(), e1dn.copy()
            upd = active
            if kk <= i10:  # a run stopped before 10 s reports its last row, as summarize() of its rows does
                e1_norm10 = np.where(upd, e1n, e1_norm10)
            e1_norm_last = np.where(upd, e1n, e1_norm_last)
            e1_tail[kk % tail_rows] = np.where(upd, e1n, e1_tail[kk % tail_rows])
            e1d_norm_last = np.where(upd, e1dn, e1d_norm_last)
            theta_last = np.where(upd, th, theta_last)
            theta_max = np.where(upd, np.maximum(theta_max, th), theta_max)
            for i in range(r):
                tau_max[i] = np.where(upd, np.maximum(tau_max[i], np.abs(tau_new[i])), tau_max[i])
            elam = sum(np.abs(lam[i] - lamdk[i]) for i in range(m)) if m == 1 else \
                np.max(np.abs(np.array([lam[i] - lamdk[i] for i in range(m)])), axis=0)
            elam_max = np.where(upd, np.maximum(elam_max, elam), elam_max)
            res_abs = np.max(np.abs(np.array(res)), axis=0)
            res_max = np.where(upd, np.maximum(res_max, res_abs), res_max)
            samples += upd
            if traces is not None:
                traces["e1_norm"][kk], traces["theta_hat"][kk] = e1n, th
                traces["tau_saturated"][kk] = saturated
                traces["adaptation_frozen"][kk] = integrals_new[6] if robust else False
            # commit the controller state (stopped runs are frozen with tau = 0)
            integrals = integrals_new
            tau = [np.where(active, v, 0.0) for v in tau_new]
            # 3. plant: RK4 substeps with tau held (through the real loop's actuation when there is one)
            if actuation is None:
                q, z, zd = rk4_substeps(lambda qq, vv: rhs(qq, vv, tau, np, p_true), q, z, zd, h, n_sub)
            else:
                for tau_applied, steps in actuation.schedule(tau):
                    q, z, zd = rk4_substeps(lambda qq, vv: rhs(qq, vv, tau_applied, np, p_true), q, z, zd, h, steps)
                tau = tau_applied   # the plant's held input, for its multiplier at the next sample
            if progress is not None and (kk + 1) % step == 0:
                progress(kk + 1, K)
    wall = time.perf_counter() - wall0
    out = []
    for j in range(N):
        s = {
            "scenario": config.scenario, "duration_s": float(config.run.duration),
            "control_rate_hz": float(config.run.control_rate_hz), "samples": int(samples[j]),
            "e1_norm_initial": float(e1_norm0[j]),
            "e1_norm_at_10s": float(e1_norm10[j]) if reaches_10s and samples[j] > i10 else None,
            "e1_norm_final": float(e1_norm_last[j]),
            "e1_norm_final_median_1s": float(np.nanmedian(e1_tail[:, j])), "e1_dot_norm_final": float(e1d_norm_last[j]),
            "theta_hat_final": float(theta_last[j]), "theta_hat_max": float(theta_max[j]),
            "tau_max_abs": [float(tau_max[i][j]) for i in range(r)], "e_lambda_max_abs": float(elam_max[j]),
            "constraint_residual_max_abs": float(res_max[j]), "wall_time_s": wall / N,
        }
        assert tuple(s) == SUMMARY_KEYS
        s["run"] = j
        keys = ("q0", "z0", "z_dot0") + tuple(_file_parameters(model)) if _file_parameters(model) else BATCH_PARAMETERS
        s["parameters"] = {key: (float(par[key][j]) if par[key].ndim == 1 else par[key][j].tolist())
                           for key in keys}
        s["error"] = errors[j]
        out.append(s)
    return out
