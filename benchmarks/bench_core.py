"""Benchmark of affine_nh_core (run by scripts/bench_core.sh; not a test).

1. The paper scenario (20 s at 1 kHz) with affine_nh_core.closed_loop.run_closed_loop against a
   straightforward per-step numpy implementation of the same loop (`baseline_run` below: generic
   numpy matrices each step, np.linalg.solve, no specialisation), measured in the same process.
   The two trajectories must agree (asserted).
2. A batch of N runs with affine_nh_core.batch.run_batch, in runs*steps/s, against the baseline's
   steps/s.
3. Robust options (bench_robust): AdaptiveController._update with every option on against off over
   the recorded inputs of run 1 (target <= 1.2x), and the batch with 20 ms actuation delay,
   measurement noise and the options against the baseline of 1 (target >= 100x).
4. The boat generated from its system file against the hand-written boat (paper run), and the cold
   and cached load times of the file.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "src", "affine_nh_core"))

from affine_nh_core.batch import run_batch, sample_parameters  # noqa: E402
from affine_nh_core.closed_loop import run_closed_loop, summarize  # noqa: E402
from affine_nh_core.commands import interrupted, raise_on_sigterm, require_count, require_seconds  # noqa: E402
from affine_nh_core.config import build_model, build_nominal_model, build_reference, load_config  # noqa: E402
from affine_nh_core.errors import ConfigError  # noqa: E402
from affine_nh_core.resources import check_run_size  # noqa: E402


def baseline_run(cfg):
    """The same loop (sampling convention, RK4 + ZOH, eq. 15/19/20 with trapezoidal integrals),
    written the obvious way: numpy matrices from the model each step and np.linalg.solve."""
    model, nominal, ref = build_model(cfg), build_nominal_model(cfg), build_reference(cfg)
    g = cfg.controller
    Ts, K = cfg.control_period, cfg.samples
    n_sub = max(1, int(math.ceil(Ts / cfg.run.integrator_dt - 1e-9)))
    h = Ts / n_sub
    n = model.n

    def f(y, tau):
        q, zd = y[:n], y[n + 2:]
        S = model.S(q)
        q_dot = S @ zd + model.eta(q)
        M, Vm = model.M(q), model.V(q, q_dot)
        lhs = S.T @ M @ S
        rhs = S.T @ (model.B(q) @ tau - M @ (model.S_dot(q, q_dot) @ zd + model.eta_dot(q, q_dot))
                     - Vm @ q_dot - model.G(q))
        return np.concatenate([q_dot, zd, np.linalg.solve(lhs, rhs)])

    def outputs(y, tau):
        q, zd = y[:n], y[n + 2:]
        dy = f(y, tau)
        q_dot, zdd = dy[:n], dy[n + 2:]
        S = model.S(q)
        q_ddot = S @ zdd + model.S_dot(q, q_dot) @ zd + model.eta_dot(q, q_dot)
        J = model.J(q)
        lam = np.linalg.solve(J.T @ J, J.T @ (model.M(q) @ q_ddot + model.V(q, q_dot) @ q_dot + model.G(q)
                                              - model.B(q) @ tau))
        return q_dot, lam, J.T @ q_dot - model.A(q)

    y = np.concatenate([cfg.plant.q0, cfg.plant.z0, cfg.plant.z_dot0])
    tau = np.zeros(model.r)
    theta_hat, mu = g.theta_hat0, np.zeros(2)
    e2_prev = f_prev = None
    l1_prev = 0.0
    q_d = np.array(cfg.reference.q_d0, float)
    rows = {key: [] for key in ("t", "q", "q_d", "z", "e1", "e1_dot", "tau", "theta_hat", "multiplier",
                                "multiplier_error", "constraint_residual")}
    for k in range(K):
        t = k * Ts
        q, z, zd = y[:n], y[n:n + 2], y[n + 2:]
        q_dot, lam, res = outputs(y, tau)
        r = r_next if k > 0 else ref.sample(t)  # the sample at t_k was taken for q_d in the previous step
        e1 = r.z_d - z
        e1_dot = r.z_d_dot - zd
        e2 = e1_dot + g.alpha1 * e1
        l1 = np.sum(np.abs(e2))
        if k == 0:
            fk = (g.ks + 1) * g.alpha2 * e2 + theta_hat * np.sign(e2)
            mu = np.zeros(2)
        else:
            theta_hat = theta_hat + (l1 - l1_prev) / g.gamma + g.alpha2 / g.gamma * 0.5 * Ts * (l1_prev + l1)
            fk = (g.ks + 1) * g.alpha2 * e2 + theta_hat * np.sign(e2)
            mu = mu + (g.ks + 1) * (e2 - e2_prev) + 0.5 * Ts * (f_prev + fk)
        e2_prev, f_prev, l1_prev = e2, fk, l1
        S = nominal.S(q)
        Mn, Vn = nominal.M(q), nominal.V(q, q_dot)
        M0 = Mn @ S
        V0 = Mn @ nominal.S_dot(q, q_dot) + Vn @ S
        G0 = Mn @ nominal.eta_dot(q, q_dot) + Vn @ nominal.eta(q) + nominal.G(q)
        S1 = np.linalg.solve(S.T @ S, S.T)
        B1 = S.T @ nominal.B(q)
        if np.linalg.cond(B1) > g.singularity_condition_max:
            raise RuntimeError(f"singular S^T B at t={t}")
        tau = np.linalg.solve(B1, S.T @ (M0 @ r.z_d_ddot + V0 @ r.z_d_dot + G0 + S1.T @ mu))
        e_lam = lam - r.multiplier_d
        for key, val in (("t", t), ("q", q.copy()), ("q_d", q_d.copy()), ("z", z.copy()), ("e1", e1),
                         ("e1_dot", e1_dot), ("tau", tau), ("theta_hat", theta_hat), ("multiplier", lam),
                         ("multiplier_error", e_lam), ("constraint_residual", res)):
            rows[key].append(val)
        # desired path, eq. (7), RK4 on the same grid
        r_next = ref.sample((k + 1) * Ts)
        zd0, zdm, zd1 = r.z_d_dot, ref.sample(t + 0.5 * Ts).z_d_dot, r_next.z_d_dot
        kin = lambda qq, v: model.S(qq) @ v + model.eta(qq)  # noqa: E731
        a = kin(q_d, zd0)
        b = kin(q_d + 0.5 * Ts * a, zdm)
        c = kin(q_d + 0.5 * Ts * b, zdm)
        d = kin(q_d + Ts * c, zd1)
        q_d = q_d + Ts / 6.0 * (a + 2 * b + 2 * c + d)
        # plant, RK4 with tau held
        for _ in range(n_sub):
            k1 = f(y, tau)
            k2 = f(y + 0.5 * h * k1, tau)
            k3 = f(y + 0.5 * h * k2, tau)
            k4 = f(y + h * k3, tau)
            y = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return {key: np.array(v) for key, v in rows.items()}


def bench_system_file(repeat: int) -> float:
    """The boat from config/systems/boat_on_river.yaml against the hand-written boat (same paper run,
    same process), and the cold (sympy) and cached load times of the file; returns the time ratio."""
    import tempfile
    from affine_nh_core import system_file
    path = os.path.join(HERE, "..", "config", "systems", "boat_on_river.yaml")
    with tempfile.TemporaryDirectory() as cache:
        os.environ["AFFINE_NH_CACHE_DIR"] = cache
        system_file._LOADED.clear()
        t0 = time.perf_counter()
        system_file.load_system(path)
        cold = time.perf_counter() - t0
        cached = []
        for _ in range(5):
            system_file._LOADED.clear()       # the in-process table too: read, check and compile the entry
            t0 = time.perf_counter()
            hit = system_file.load_system(path).info.cache_hit
            cached.append(time.perf_counter() - t0)
        hand = load_config(scenario="paper")
        generated = load_config(scenario="paper", overrides={"plant.system": f"file:{path}"})
        times, runs = {"hand": [], "generated": []}, {}
        for _ in range(repeat):          # interleaved, so that a change of load hits both alike
            for name, cfg in (("hand", hand), ("generated", generated)):
                t0 = time.perf_counter()
                runs[name] = run_closed_loop(cfg)
                times[name].append(time.perf_counter() - t0)
        a, b = runs["hand"], runs["generated"]
        t_hand, t_gen = times["hand"], times["generated"]
        del os.environ["AFFINE_NH_CACHE_DIR"]
    th, tg = min(t_hand), min(t_gen)
    ratio = tg / th
    print(f"[bench_core] system file config/systems/boat_on_river.yaml (paper run, best of {repeat})")
    print(f"  hand-written boat (boat.py)    : {th:8.3f} s")
    print(f"  generated boat (system file)   : {tg:8.3f} s   ratio {ratio:.2f} x   (target <= 1.5 x: "
          f"{'met' if ratio <= 1.5 else 'MISSED'}); max |tau difference| {np.max(np.abs(a.tau - b.tau)):.1e}")
    print(f"  load, cold (derive with sympy, incl. its import): {cold:8.3f} s")
    print(f"  load, cached (cache hit: {hit})           : {min(cached) * 1e3:8.2f} ms   (cold / cached "
          f"{cold / min(cached):.0f} x)")
    return ratio


def parse_args(argv=None) -> argparse.Namespace:
    """The options, each checked up front (exit 2 naming it): counts >= 1, a finite positive duration
    whose batch fits in memory."""
    ap = argparse.ArgumentParser(prog="bench_core.sh", description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2, help="timed repetitions of each single run (best is kept)")
    ap.add_argument("--batch-runs", type=int, default=1000)
    ap.add_argument("--batch-duration", type=float, default=20.0, help="s simulated per batch run")
    ap.add_argument("--strict", action="store_true", help="exit 1 when a target ratio is missed")
    args = ap.parse_args(argv)
    require_count(ap, "--repeat", args.repeat)
    require_count(ap, "--batch-runs", args.batch_runs)
    require_seconds(ap, "--batch-duration", args.batch_duration)
    try:
        check_run_size(load_config(scenario="paper", overrides={"run.duration": args.batch_duration}),
                       holds="batch", runs=args.batch_runs)
    except ConfigError as exc:
        ap.error(f"--batch-runs {args.batch_runs} --batch-duration {args.batch_duration:g}: {exc}")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    raise_on_sigterm()
    try:
        return _benchmark(args)
    except KeyboardInterrupt as exc:   # Ctrl-C or SIGTERM: one line, no traceback (nothing was started)
        return interrupted("bench_core", exc)


def _benchmark(args) -> int:
    """The single run, the batch, the robust options and the system file, printed as they come."""
    cfg = load_config(scenario="paper")
    K = cfg.samples
    print(f"[bench_core] paper scenario: {cfg.run.duration:g} s at {cfg.run.control_rate_hz:g} Hz = {K} steps, "
          f"RK4 dt = {cfg.run.integrator_dt:g} s; best of {args.repeat}")
    t_base, t_ours = [], []
    base = ours = None
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        base = baseline_run(cfg)
        t_base.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ours = run_closed_loop(cfg)
        t_ours.append(time.perf_counter() - t0)
    tb, to = min(t_base), min(t_ours)
    diffs = {key: float(np.max(np.abs(np.asarray(base[key]) - np.asarray(getattr(ours, key)))))
             for key in ("q", "q_d", "z", "e1", "tau", "theta_hat", "multiplier")}
    agree = all(v < 1e-9 for v in diffs.values())
    print(f"  baseline, per-step numpy      : {tb:8.3f} s   ({K / tb:10.0f} steps/s)")
    print(f"  affine_nh_core.run_closed_loop: {to:8.3f} s   ({K / to:10.0f} steps/s)")
    ratio1 = tb / to
    print(f"  speed-up                      : {ratio1:8.1f} x   (target >= 5 x: {'met' if ratio1 >= 5 else 'MISSED'})")
    print("  same trajectory (max |baseline - ours|): "
          + ", ".join(f"{k} {v:.1e}" for k, v in diffs.items()) + ("  OK" if agree else "  DISAGREE"))
    s = summarize(ours, "paper", to)
    print(f"  |e1| {s['e1_norm_initial']:.4g} -> {s['e1_norm_final']:.4g}")
    if not agree:
        print("[bench_core] FAILED: the baseline and affine_nh_core disagree", file=sys.stderr)
        return 1

    N = args.batch_runs
    bcfg = load_config(scenario="paper", overrides={"run.duration": args.batch_duration})
    Kb = bcfg.samples
    par = sample_parameters(bcfg, N, {"m0": (0.0, 0.3), "I0": (0.0, 0.3)}, seed=0)
    par["m0"][0], par["I0"][0] = bcfg.plant.m0, bcfg.plant.I0  # run 0 is the paper's: checked below
    print(f"[bench_core] batch: {N} runs x {Kb} steps (m0, I0 ~ U(0, 0.3)), vectorised over runs")
    t0 = time.perf_counter()
    res = run_batch(bcfg, par)
    tbatch = time.perf_counter() - t0
    single = summarize(run_closed_loop(bcfg), "paper", 0.0)
    assert res[0]["e1_norm_final"] == single["e1_norm_final"] or \
        abs(res[0]["e1_norm_final"] - single["e1_norm_final"]) < 1e-12, "batch run 0 differs from the single run"
    failed = sum(1 for r in res if r["error"])
    thr_batch = N * Kb / tbatch
    thr_base = K / tb
    ratio2 = thr_batch / thr_base
    print(f"  affine_nh_core.batch.run_batch: {tbatch:8.3f} s   ({thr_batch:12.0f} runs*steps/s), {failed} runs stopped")
    print(f"  baseline (per-step numpy)     :              ({thr_base:12.0f} runs*steps/s)")
    print(f"  throughput ratio              : {ratio2:8.1f} x   (target >= 200 x: {'met' if ratio2 >= 200 else 'MISSED'})")
    ratio3 = bench_system_file(args.repeat)
    if args.strict and ratio3 > 1.5:
        return 1
    ok = ratio1 >= 5 and ratio2 >= 200
    ok = bench_robust(args, ours, bcfg, par, thr_base, thr_batch) and ok
    if args.strict and not ok:
        return 1
    return 0


ROBUST_ON = {"controller.boundary_layer": [0.3], "controller.adaptation_dead_zone": 0.03,
             "controller.theta_hat_max": 5.0, "controller.leakage": 0.05}


def _update_time(controller, rows, repeat: int) -> float:
    """Best-of-`repeat` CPU seconds (process_time: steadier than wall time on a shared machine) for
    controller._update over the recorded rows (reset before each pass)."""
    best = float("inf")
    update = controller._update
    for _ in range(repeat):
        controller.reset()
        t0 = time.process_time()
        for row in rows:
            update(*row)
        best = min(best, time.process_time() - t0)
    return best


def bench_robust(args, ours, bcfg, par, thr_base: float, thr_batch: float) -> bool:
    """Issue 11: the update with every robust option on against the update with them off (same recorded
    inputs, interleaved, same run; target <= 1.2x), and the batch with actuation delay and measurement
    noise against the per-step numpy baseline (target >= 100x)."""
    from affine_nh_core.config import build_controller, build_reference
    cfg = load_config(scenario="paper")
    zd, zd1, zd2, _, lam_d = build_reference(cfg).evaluate(ours.t)
    rows = list(zip(ours.q.tolist(), ours.q_dot.tolist(), ours.z.tolist(), ours.z_dot.tolist(),
                    ours.multiplier.tolist(), zd.tolist(), zd1.tolist(), zd2.tolist(), lam_d.tolist()))
    print(f"[bench_core] robust options (issue 11): controller._update over the {len(rows)} recorded samples "
          f"of the paper run, best of {2 * args.repeat + 1}, interleaved")
    ok = True
    for label, limit in (("tau_limit [10, 3] (never reached)", [10.0, 3.0]),
                         ("tau_limit [2, 0.5] (anti-windup active)", [2.0, 0.5])):
        off = build_controller(cfg)
        on = build_controller(load_config(scenario="paper", overrides={**ROBUST_ON, "controller.tau_limit": limit}))
        t_off = t_on = float("inf")
        for _ in range(2 * args.repeat + 1):
            t_off = min(t_off, _update_time(off, rows, 1))
            t_on = min(t_on, _update_time(on, rows, 1))
        ratio = t_on / t_off
        saturated = sum(1 for row in rows if on._update(*row)[9]) if limit[0] < 3 else 0
        print(f"  options off                   : {1e6 * t_off / len(rows):8.2f} us per update")
        print(f"  all on, {label:<38s}: {1e6 * t_on / len(rows):8.2f} us per update   ratio {ratio:5.3f} x "
              f"(target <= 1.2 x: {'met' if ratio <= 1.2 else 'MISSED'})"
              + (f"; saturated in {saturated} samples" if saturated else ""))
        ok = ok and ratio <= 1.2
    N = args.batch_runs
    ncfg = load_config(scenario="paper", overrides={"run.duration": bcfg.run.duration, "run.actuation_delay": 0.02,
                                                    "run.measurement_noise": [1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3],
                                                    "run.seed": 1, **ROBUST_ON})
    print(f"[bench_core] batch with 20 ms actuation delay, measurement noise and the robust options: "
          f"{N} runs x {ncfg.samples} steps")
    t0 = time.perf_counter()
    res = run_batch(ncfg, par)
    tbatch = time.perf_counter() - t0
    thr = N * ncfg.samples / tbatch
    ratio = thr / thr_base
    failed = sum(1 for r in res if r["error"])
    print(f"  run_batch, delay + noise      : {tbatch:8.3f} s   ({thr:12.0f} runs*steps/s), {failed} runs stopped")
    print(f"  throughput ratio              : {ratio:8.1f} x   (target >= 100 x: {'met' if ratio >= 100 else 'MISSED'})"
          f"; {thr_batch / thr:.2f} x the cost of the plain batch above")
    return ok and ratio >= 100


if __name__ == "__main__":
    sys.exit(main())
