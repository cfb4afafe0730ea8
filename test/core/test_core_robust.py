"""Robust options of the controller (boundary layer, dead zone, projection, leakage, tau_limit with
anti-windup) and the real loop offline (actuation delay, vehicle limit, lag, measurement noise).

The paper's law is pinned by a transcription of eq. (11)-(13), (15), (19) and Remark 4 written here
independently of the controller: with every option off, tau must equal it to 0.0."""
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from affine_nh_core.batch import run_batch
from affine_nh_core.closed_loop import run_closed_loop, simulate
from affine_nh_core.config import build_controller, build_model, build_plant, build_reference, load_config
from affine_nh_core.controller import RobustOptions
from affine_nh_core.errors import AffineNHError, ConfigError
from affine_nh_core.model import solve_small
from affine_nh_core.real_loop import Actuation, build_actuation

REPO = Path(__file__).resolve().parents[2]
VESSEL = REPO / "config" / "vessel.yaml"
REAL_LOOP = {"run.control_rate_hz": 50.0, "run.duration": 120.0, "run.actuation_delay": 0.02}


def _paper_law(cfg, rows):
    """tau_k of the paper's law from the recorded inputs of a run (same operations as eq. (19) in order)."""
    c, Ts = cfg.controller, cfg.control_period
    a1, a2, ks1, gam = c.alpha1, c.alpha2, c.ks + 1.0, c.gamma
    nominal = build_controller(cfg).nominal_model
    sgn = lambda v: 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)  # noqa: E731
    out, prev = [], None
    for q, q_dot, z, z_dot, zd, zd1, zd2 in rows:
        e1 = [zd[i] - z[i] for i in range(2)]
        e2 = [(zd1[i] - z_dot[i]) + a1 * e1[i] for i in range(2)]
        l1 = sum(abs(v) for v in e2)
        if prev is None:
            theta, mu = float(c.theta_hat0), [v - v for v in e2]
        else:
            theta_p, mu_p, f_p, e2_p, l1_p = prev
            theta = theta_p + (l1 - l1_p) / gam + (a2 / gam) * 0.5 * Ts * (l1_p + l1)          # Remark 4
        f = [ks1 * a2 * e2[i] + theta * sgn(e2[i]) for i in range(2)]
        if prev is not None:
            mu = [mu_p[i] + ks1 * (e2[i] - e2_p[i]) + 0.5 * Ts * (f_p[i] + f[i]) for i in range(2)]  # (19)
        prev = (theta, mu, f, e2, l1)
        M1, V1, G1, B1 = nominal.reduced_terms(q, q_dot)
        rhs = [sum(M1[i][j] * zd2[j] + V1[i][j] * zd1[j] for j in range(2)) + G1[i] + mu[i] for i in range(2)]
        out.append(solve_small(B1, rhs))                                                        # (15), S^T
    return np.array(out)


def test_all_options_off_is_the_paper_law_to_zero_over_the_20s_paper_run():
    cfg = load_config(REPO / "config" / "paper.yaml")
    ts = run_closed_loop(cfg)
    zd, zd1, zd2, _, _ = build_reference(cfg).evaluate(ts.t)
    rows = zip(ts.q.tolist(), ts.q_dot.tolist(), ts.z.tolist(), ts.z_dot.tolist(), zd.tolist(), zd1.tolist(),
               zd2.tolist())
    assert len(ts) == 20000
    assert np.max(np.abs(ts.tau - _paper_law(cfg, rows))) == 0.0
    assert not ts.tau_saturated.any() and not ts.adaptation_frozen.any()


def test_the_robust_path_with_neutral_options_reproduces_the_law_closely():
    """theta_hat_max and tau_limit far away: the robust code path, same law (up to rounding)."""
    exact = run_closed_loop(load_config(overrides={"run.duration": 5.0}))
    neutral = run_closed_loop(load_config(overrides={"run.duration": 5.0, "controller.theta_hat_max": 1e6,
                                                     "controller.tau_limit": [1e6, 1e6]}))
    np.testing.assert_allclose(neutral.tau, exact.tau, rtol=0, atol=1e-9)


def test_boundary_layer_tends_to_sgn():
    base = {"run.duration": 3.0, "run.control_rate_hz": 200.0}
    exact = run_closed_loop(load_config(overrides=base))
    gaps = []
    for phi in (0.1, 0.01, 1e-3, 1e-12):
        ts = run_closed_loop(load_config(overrides={**base, "controller.boundary_layer": phi}))
        gaps.append(np.max(np.abs(ts.tau - exact.tau)))
    assert gaps == sorted(gaps, reverse=True) and gaps[0] > 1e-3
    assert gaps[-1] < 1e-9


def test_dead_zone_freezes_theta_hat_exactly():
    frozen_all = run_closed_loop(load_config(overrides={"run.duration": 3.0, "controller.adaptation_dead_zone": 1e3}))
    assert np.all(frozen_all.theta_hat == 1.0) and frozen_all.adaptation_frozen[1:].all()
    ts = run_closed_loop(load_config(overrides={**REAL_LOOP, "run.duration": 40.0,
                                                "controller.adaptation_dead_zone": 0.03,
                                                "controller.boundary_layer": 0.3}))
    frozen = ts.adaptation_frozen[1:] > 0
    assert 0.1 < frozen.mean() < 1.0                           # it adapts in the transient, then stops
    assert np.all(np.diff(ts.theta_hat)[frozen] == 0.0)
    assert np.any(np.diff(ts.theta_hat)[~frozen] != 0.0)


@pytest.fixture(scope="module")
def drifting():
    """The paper's law at 50 Hz under 20 ms delay for 120 s (Theta_hat drifts)."""
    return run_closed_loop(load_config(overrides=REAL_LOOP))


def test_projection_keeps_theta_hat_in_bounds_where_it_drifts(drifting):
    assert drifting.theta_hat[-1] > 5.0                        # the paper's law under 20 ms delay
    ts = run_closed_loop(load_config(overrides={**REAL_LOOP, "controller.theta_hat_max": 2.0}))
    assert np.max(ts.theta_hat) <= 2.0 and np.min(ts.theta_hat) >= 0.0
    assert np.max(ts.theta_hat) == 2.0                         # it does reach the bound


def test_leakage_keeps_theta_hat_bounded_where_it_otherwise_drifts(drifting):
    ts = run_closed_loop(load_config(overrides={**REAL_LOOP, "controller.leakage": 0.1}))
    late = ts.t >= 60.0
    assert np.ptp(drifting.theta_hat[late]) > 2.0
    assert np.max(ts.theta_hat) < 2.0 and np.ptp(ts.theta_hat[late]) < 0.2


def test_anti_windup_bounds_tau_and_mu_and_recovers():
    """tau_limit below the transient's 4.4 N: with anti-windup tau stays in bounds, mu stays bounded and
    the loop recovers; the same limit in the vehicle only (no anti-windup) winds mu up and loses the loop."""
    base = {"run.control_rate_hz": 100.0, "run.duration": 30.0}
    ts = run_closed_loop(load_config(overrides={**base, "controller.tau_limit": [2.0, 0.5]}))
    assert np.all(np.abs(ts.tau) <= [2.0, 0.5])
    assert ts.tau_saturated.any() and not ts.tau_saturated[ts.t > 10.0].any()   # saturated in the transient only
    assert np.max(np.abs(ts.mu[:, 0])) < 3.0
    assert ts.e1_norm[-1] < 5e-3 and ts.e1_norm[-1] < ts.e1_norm[0] / 300
    with pytest.raises(AffineNHError):                         # anti-windup off: windup, then divergence
        run_closed_loop(load_config(overrides={**base, "plant.tau_limit": [2.0, 0.5]}))


def _open_loop(cfg, taus, actuation):
    plant = build_plant(cfg, build_model(cfg))
    states = []
    for tau in taus:
        if actuation is None:
            plant._advance(tau, cfg.control_period)
        else:
            for u, steps in actuation.schedule(tau):
                plant._advance(u, steps * actuation.h)
        states.append(plant._q + plant._z_dot)
    return np.array(states)


@pytest.mark.parametrize("delay_steps", [1, 7, 20, 33])
def test_actuation_delay_shifts_the_effect_of_tau_by_exactly_k_plant_steps(delay_steps):
    """Driven by the same tau sequence, a delay of k plant steps equals applying the sequence k steps later
    plant step by plant step; integrator_dt = 1 ms, control period 20 ms."""
    cfg = load_config(overrides={"run.control_rate_hz": 50.0, "run.actuation_delay": delay_steps * 1e-3})
    rng = np.random.default_rng(5)
    taus = rng.uniform(-1.0, 1.0, size=(12, 2)).tolist()
    delayed = _open_loop(cfg, taus, build_actuation(cfg, 2))
    plant = build_plant(cfg, build_model(cfg))
    expected = []
    for k in range(len(taus)):
        for j in range(20):
            c = (20 * k + j - delay_steps) // 20
            plant._advance(taus[c] if c >= 0 else [0.0, 0.0], 1e-3)
        expected.append(plant._q + plant._z_dot)
    np.testing.assert_allclose(delayed, np.array(expected), rtol=0, atol=1e-12)
    undelayed = _open_loop(cfg, taus, None)
    assert np.max(np.abs(delayed - undelayed)) > 1e-4          # the delay is visible


def test_actuator_lag_and_vehicle_limit():
    lag = Actuation(1, 10, 1e-3, 0, time_constant=0.02, tau_limit=[0.5])
    applied = [u[0] for _ in range(5) for u, steps in lag.schedule([1.0]) for _ in range(steps)]
    t = 1e-3 * np.arange(1, 51)
    np.testing.assert_allclose(applied, 0.5 * (1 - np.exp(-t / 0.02)), rtol=1e-12)   # first order, to the limit


def test_vessel_defaults_beat_the_paper_law_under_20ms_delay(drifting):
    """The issue's acceptance test offline: 50 Hz, 20 ms delay, 120 s."""
    paper = drifting
    vessel = run_closed_loop(load_config(VESSEL, overrides=REAL_LOOP))
    last = paper.t >= 100.0
    assert np.median(paper.e1_norm[last]) >= 5.0 * np.median(vessel.e1_norm[last])
    theta_60 = vessel.theta_hat[np.argmin(np.abs(vessel.t - 60.0))]
    assert abs(vessel.theta_hat[-1] - theta_60) < 0.01 * theta_60
    assert np.all(np.abs(vessel.tau) <= [10.0, 3.0])


def test_noise_is_seeded_and_the_batch_matches_the_single_run():
    ov = {**REAL_LOOP, "run.duration": 4.0, "run.measurement_noise": [0.01, 0.01, 0.005, 0.02, 0.02, 0.01],
          "run.seed": 3, "plant.actuator_time_constant": 0.02, "plant.tau_limit": [8.0, 2.0]}
    cfg = load_config(VESSEL, overrides=ov)
    a, b = run_closed_loop(cfg), run_closed_loop(cfg)
    assert np.array_equal(a.tau, b.tau)
    other = run_closed_loop(load_config(VESSEL, overrides={**ov, "run.seed": 4}))
    assert not np.array_equal(a.tau, other.tau)
    clean = run_closed_loop(load_config(VESSEL, overrides={**ov, "run.measurement_noise": [0.0]}))
    assert 0 < np.max(np.abs(a.tau - clean.tau))
    traces = {}
    summary = run_batch(cfg, traces=traces)[0]
    assert summary["error"] is None
    np.testing.assert_allclose(traces["theta_hat"][:, 0], a.theta_hat, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(summary["e1_norm_final"], np.linalg.norm(a.z_d[-1] - a.z[-1]), rtol=1e-9)


def test_batch_sweeps_delay_and_boundary_layer_like_single_runs():
    cfg = load_config(overrides={**REAL_LOOP, "run.duration": 6.0, "controller.tau_limit": [3.0, 1.0],
                                 "controller.adaptation_dead_zone": 0.03})
    delays, phis = np.array([0.0, 0.013, 0.05]), np.array([0.3, 0.0, 0.1])
    traces = {}
    summaries = run_batch(cfg, {"actuation_delay": delays, "boundary_layer": phis}, traces=traces)
    for j in range(3):
        single = run_closed_loop(load_config(overrides={**REAL_LOOP, "run.duration": 6.0,
                                                        "controller.tau_limit": [3.0, 1.0],
                                                        "controller.adaptation_dead_zone": 0.03,
                                                        "run.actuation_delay": float(delays[j]),
                                                        "controller.boundary_layer": float(phis[j])}))
        np.testing.assert_allclose(traces["theta_hat"][:, j], single.theta_hat, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(traces["e1_norm"][:, j], single.e1_norm, rtol=1e-7, atol=1e-10)
        assert np.array_equal(traces["tau_saturated"][:, j], single.tau_saturated > 0)
        assert summaries[j]["parameters"]["actuation_delay"] == delays[j]


@pytest.mark.parametrize("key, value, text", [
    ("controller.boundary_layer", -0.1, "controller.boundary_layer: must be finite numbers >= 0"),
    ("controller.boundary_layer", [0.1, 0.2, 0.3], "controller.boundary_layer: must have 1 or 2"),
    ("controller.adaptation_dead_zone", -1.0, "controller.adaptation_dead_zone"),
    ("controller.leakage", -0.5, "controller.leakage"),
    ("controller.leakage", 5000.0, "controller.leakage: must be < control_rate_hz"),
    ("controller.theta_hat_max", 0.5, "controller.theta_hat_max: must be >= controller.theta_hat0"),
    ("controller.tau_limit", [1.0, 2.0, 3.0], "controller.tau_limit: must have 1 or 2"),
    ("plant.tau_limit", [1.0, 2.0, 3.0], "plant.tau_limit"),
    ("plant.actuator_time_constant", -0.01, "plant.actuator_time_constant"),
    ("run.actuation_delay", 0.0015, "run.actuation_delay: must be >= 0 and a whole number of plant steps"),
    ("run.actuation_delay", -0.001, "run.actuation_delay"),
    ("run.measurement_noise", [0.1, 0.1], "run.measurement_noise: must be 1 or 6"),
    ("run.measurement_noise", 0.01, "run.seed: must be set"),
    ("run.seed", 1.5, "run.seed: must be an integer"),
    ("controller.leakage", float("nan"), "controller.leakage: must be finite"),
])
def test_bad_robust_and_real_loop_keys_name_the_key(key, value, text):
    with pytest.raises(ConfigError, match=text.replace("(", r"\(")):
        load_config(overrides={key: value})


def test_controller_options_validate_atomically():
    ctrl = build_controller(load_config())
    with pytest.raises(ConfigError, match="controller.theta_hat_max"):
        ctrl.set_options(RobustOptions(boundary_layer=(0.2,), theta_hat_max=0.5))
    assert not ctrl.options.active and ctrl._phi == [0.0, 0.0]               # nothing changed
    ctrl.set_options(RobustOptions(boundary_layer=(0.2,), theta_hat_max=3.0))
    assert ctrl._phi == [0.2, 0.2] and ctrl._robust


def _script(name, *args):
    return subprocess.run(["bash", str(REPO / "scripts" / name), *args], capture_output=True, text=True, timeout=120)


def test_simulate_runs_the_real_loop_and_rejects_bad_keys_with_exit_2(tmp_path):
    proc = _script("simulate.sh", "--config", str(VESSEL), "--duration", "2", "--out", str(tmp_path / "ok"), "--quiet",
                   "--set", "run.actuation_delay=0.02", "--set", "run.measurement_noise=0.001", "--set", "run.seed=1")
    assert proc.returncode == 0, proc.stderr
    for args, text in ((("--set", "controller.boundary_layer=-1"), "controller.boundary_layer"),
                       (("--set", "run.measurement_noise=0.01"), "run.seed"),
                       (("--set", "run.actuation_delay=0.0005"), "run.actuation_delay")):
        proc = _script("simulate.sh", *args, "--out", str(tmp_path / "bad"))
        assert proc.returncode == 2 and text in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


def test_study_robustness_writes_figure_csv_json(tmp_path):
    """A short study (the real one is 120 s; docs/vehicle-bridge.md) through scripts/study.sh."""
    proc = _script("study.sh", "robustness", "--duration", "25", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    import json
    result = json.loads((tmp_path / "robustness.json").read_text())
    assert len(result["rows"]) == 6 * 4 + 6 and (tmp_path / "robustness.png").stat().st_size > 10000
    assert (tmp_path / "robustness.csv").read_text().count("\n") == 31
    sgn = {r["delay_s"]: r for r in result["rows"] if r["boundary_layer"] == 0.0}
    assert sgn[0.04]["e1_norm_median_last_20s"] > 10 * sgn[0.0]["e1_norm_median_last_20s"]
    bad = _script("study.sh", "robustness", "--set", "controller.boundary_layer=-2", "--out", str(tmp_path / "b"))
    assert bad.returncode == 2 and "controller.boundary_layer" in bad.stderr and "Traceback" not in bad.stderr


def test_study_robustness_bad_size_and_bad_out_are_bad_input_exit_2(tmp_path):
    """A run too big for memory and an --out that cannot be a directory: one line, exit 2, before any run."""
    (tmp_path / "file").write_text("x")
    for args, text in ((("--duration", "1e9", "--out", str(tmp_path / "big")), "run.duration"),
                       (("--out", "/proc/x"), "--out /proc/x"),
                       (("--out", str(tmp_path / "file")), "--out " + str(tmp_path / "file"))):
        proc = _script("study.sh", "robustness", *args)
        assert proc.returncode == 2, proc.stderr
        assert text in proc.stderr and "Traceback" not in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


@pytest.mark.parametrize("duration", ["0.02", "20"])
def test_study_robustness_shorter_than_its_window_is_bad_input(tmp_path, duration):
    """The study judges a run by its last 20 s: a 0.02 s run wrote a csv of numbers of nothing, exit 0
    (issue 10 trial 4, N-14)."""
    proc = _script("study.sh", "robustness", "--duration", duration, "--out", str(tmp_path / "s"))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == (f"study.sh: --duration must be more than 20 s (the study's median |e1| is over the last "
                           f"20 s and its drift from half the run to its end), got {float(duration):g}; the paper's "
                           "is 120\n"), proc.stderr
    assert not (tmp_path / "s").exists()
