"""The offline closed loop: the paper's claims (Figs. 2-5), other scenarios, the sampling convention, npz, summary."""
import json
import math

import numpy as np
import pytest

from affine_nh_core.closed_loop import REQUIRED_FIELDS, SUMMARY_KEYS, Timeseries, run_closed_loop, simulate, summarize
from affine_nh_core.config import build_controller, build_model, build_plant, build_reference, load_config
from affine_nh_core.errors import InvalidInputError, SingularInputMatrixError


@pytest.fixture(scope="module")
def paper_run():
    return run_closed_loop(load_config(scenario="paper"))


def _converges(ts, factor=1000.0):
    e = ts.e1_norm
    return e[-1] * factor <= e[0], e[0] / e[-1]


def test_paper_scenario_converges_three_orders(paper_run):
    ts = paper_run
    assert len(ts) == 20000 and ts.t[-1] == pytest.approx(19.999)
    ok, ratio = _converges(ts)
    assert ok, f"||e1|| fell only by {ratio:.1f}x"
    assert ts.e1_dot_norm[-1] < 1e-2 * ts.e1_dot_norm[0]
    # Fig. 4: theta_hat and e_lambda bounded (theta_hat settles); Fig. 5: tau bounded
    assert np.all(np.isfinite(ts.theta_hat)) and ts.theta_hat.max() < 5.0
    late = ts.theta_hat[ts.t > 15.0]
    assert late.max() - late.min() < 0.01
    assert np.max(np.abs(ts.multiplier_error)) < 10.0
    assert np.max(np.abs(ts.tau)) < 10.0


def test_constraint_residual_stays_at_rounding_over_20s(paper_run):
    assert np.max(np.abs(paper_run.constraint_residual)) < 1e-9
    model = build_model(load_config(scenario="paper"))
    # and the recorded q, q' satisfy J^T q' = A independently of the plant's own report
    idx = np.arange(0, 20000, 997)
    res = [model.J(paper_run.q[i]).T @ paper_run.q_dot[i] - model.A(paper_run.q[i]) for i in idx]
    assert np.max(np.abs(res)) < 1e-9


def test_paper_run_rows_follow_the_sampling_convention(paper_run):
    ts = paper_run
    assert np.allclose(ts.e1, ts.z_d - ts.z, atol=1e-15)
    assert np.array_equal(ts.theta_hat[:1], [1.0])
    assert np.all(ts.mu[0] == 0.0)
    assert np.allclose(ts.multiplier_error, ts.multiplier - 5.0)
    # the first state's multiplier is computed with tau = 0 (nothing held yet)
    model = build_model(load_config(scenario="paper"))
    _, zdd = model.reduced_rhs(ts.q[0].tolist(), ts.z_dot[0].tolist(), [0.0, 0.0])
    assert ts.multiplier[0, 0] == pytest.approx(model.multiplier(ts.q[0].tolist(), ts.z_dot[0].tolist(), zdd, [0, 0])[0])
    # q_d is the closed form of the paper's desired path
    t = ts.t
    assert np.allclose(ts.q_d, np.column_stack([np.sin(t) - np.cos(t), np.sin(t), np.full_like(t, math.pi / 4)]),
                       atol=1e-9)


def test_public_api_loop_equals_the_offline_loop(paper_run):
    """plant.state -> controller.update -> plant.advance with the public (validated) API gives the same rows."""
    cfg = load_config(scenario="paper")
    plant, ctrl, ref = build_plant(cfg), build_controller(cfg), build_reference(cfg)
    Ts = cfg.control_period
    for k in range(400):
        s = plant.state
        out = ctrl.update(s.q, s.q_dot, s.z, s.z_dot, s.multiplier, ref.sample(k * Ts))
        assert np.array_equal(s.q, paper_run.q[k])
        assert np.array_equal(out.tau, paper_run.tau[k])
        assert out.theta_hat == paper_run.theta_hat[k]
        plant.advance(out.tau, Ts)


@pytest.mark.parametrize("scenario", ["paper_heading_b", "wheeled_robot", "parabolic_river"])
def test_other_scenarios_converge(scenario):
    ts = run_closed_loop(load_config(scenario=scenario))
    ok, ratio = _converges(ts)
    assert ok, f"{scenario}: ||e1|| fell only by {ratio:.1f}x"
    assert np.max(np.abs(ts.constraint_residual)) < 1e-9
    assert np.max(np.abs(ts.tau)) < 20.0 and ts.theta_hat.max() < 5.0
    assert np.max(np.abs(ts.multiplier_error)) < 20.0


def test_paper_b_driven_to_theta_zero_raises_singularity_error():
    cfg = load_config(scenario="paper", overrides={"reference.type": "constant", "reference.z_d": [2.0, 0.0],
                                                   "reference.q_d0": [-1.0, 0.0, 0.0], "run.duration": 30.0})
    with pytest.raises(SingularInputMatrixError) as err:
        run_closed_loop(cfg)
    exc = err.value
    assert "condition number" in str(exc) and "run stopped at t =" in str(exc)
    assert exc.condition_number > 100.0 and abs(exc.q[2]) < 0.006
    partial = exc.partial
    assert len(partial) == exc.step > 0
    # up to the stop every tau was finite and moderate: no huge tau was ever returned
    assert np.all(np.isfinite(partial.tau)) and np.max(np.abs(partial.tau)) < 100.0
    # the same reference with the heading-aligned B is fine
    ts = run_closed_loop(load_config(overrides={"plant.input_matrix": "heading", "reference.type": "constant",
                                                "reference.z_d": [2.0, 0.0], "reference.q_d0": [-1.0, 0.0, 0.0],
                                                "run.duration": 10.0}))
    assert abs(ts.z[-1, 1]) < 1e-3


def test_scipy_integrator_gives_the_same_run():
    base = {"run.duration": 2.0}
    a = run_closed_loop(load_config(overrides=base))
    b = run_closed_loop(load_config(overrides={**base, "plant.integrator": "scipy"}))
    assert np.max(np.abs(a.z - b.z)) < 1e-8 and np.max(np.abs(a.tau - b.tau)) < 1e-6


def test_progress_callback():
    calls = []
    run_closed_loop(load_config(overrides={"run.duration": 0.5}), progress=lambda k, K: calls.append((k, K)))
    assert calls[-1] == (500, 500) and len(calls) >= 10 and all(K == 500 for _, K in calls)


def test_npz_round_trip(paper_run, tmp_path):
    path = paper_run.save_npz(tmp_path / "ts.npz")
    back = Timeseries.load_npz(path)
    for name in REQUIRED_FIELDS + ("q_dot", "z_dot", "e2", "mu", "multiplier_command"):
        assert np.array_equal(getattr(back, name), getattr(paper_run, name)), name
    assert back.meta == paper_run.meta and back.meta["system"] == "boat_on_river"
    # a file without a required field is rejected naming it
    np.savez(tmp_path / "bad.npz", t=np.zeros(3))
    with pytest.raises(InvalidInputError, match="missing field"):
        Timeseries.load_npz(tmp_path / "bad.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InvalidInputError, match="cannot be read"):
        Timeseries.load_npz(tmp_path / "junk.npz")


def test_timeseries_rejects_misaligned_rows():
    z = np.zeros((3, 2))
    with pytest.raises(InvalidInputError, match="Timeseries.q"):
        Timeseries(np.zeros(3), np.zeros((2, 3)), np.zeros((3, 3)), z, z, z, z, z, np.zeros(3), np.zeros((3, 1)),
                   np.zeros((3, 1)), np.zeros((3, 1)))


def test_summary_has_exactly_the_keys(paper_run, tmp_path):
    s = summarize(paper_run, "paper", 1.25)
    assert tuple(s) == SUMMARY_KEYS
    json.dumps(s)
    assert s["samples"] == 20000 and s["duration_s"] == 20.0 and s["control_rate_hz"] == 1000.0
    assert s["e1_norm_at_10s"] == pytest.approx(paper_run.e1_norm[10000])
    assert s["e1_norm_final"] == pytest.approx(paper_run.e1_norm[-1])
    assert isinstance(s["tau_max_abs"], list) and len(s["tau_max_abs"]) == 2
    for key in SUMMARY_KEYS:
        if key not in ("scenario", "samples", "tau_max_abs"):
            assert isinstance(s[key], float), key
    assert s["e1_norm_initial"] / s["e1_norm_final"] > 1000.0
    # the same numbers from a Timeseries without meta (as rebuilt from a bag)
    bare = Timeseries(**{name: getattr(paper_run, name) for name in REQUIRED_FIELDS})
    s2 = summarize(bare, "paper", 1.25)
    assert s2 == s


def test_rows_kept_in_blocks_give_the_same_timeseries_and_partial(monkeypatch):
    import affine_nh_core.closed_loop as closed_loop
    import affine_nh_core.reference as reference
    cfg = load_config(overrides={"reference.type": "constant", "reference.z_d": [2.0, 0.0],
                                 "reference.q_d0": [-1.0, 0.0, 0.0], "run.duration": 3.0})
    runs = []
    for block in (reference.GRID_BLOCK, 500, 1):  # rows and reference evaluated in blocks of this size
        monkeypatch.setattr(reference, "GRID_BLOCK", block)
        with pytest.raises(SingularInputMatrixError) as err:
            closed_loop.run_closed_loop(cfg)
        runs.append(err.value)
    assert runs[0].step == runs[1].step == runs[2].step == len(runs[0].partial) > 1000
    for name in closed_loop.REQUIRED_FIELDS + closed_loop.OPTIONAL_FIELDS:
        assert np.array_equal(getattr(runs[0].partial, name), getattr(runs[1].partial, name)), name
        assert np.array_equal(getattr(runs[0].partial, name), getattr(runs[2].partial, name)), name
