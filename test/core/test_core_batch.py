"""Batch runs equal single runs with the same parameters; stopped runs are reported per run."""
import numpy as np
import pytest

from affine_nh_core.batch import run_batch, sample_parameters
from affine_nh_core.closed_loop import SUMMARY_KEYS, run_closed_loop, summarize
from affine_nh_core.config import load_config
from affine_nh_core.errors import AffineNHError, InvalidInputError


@pytest.mark.parametrize("scenario", ["paper", "wheeled_robot", "parabolic_river"])
def test_batch_equals_single_runs(scenario):
    cfg = load_config(scenario=scenario, overrides={"run.duration": 3.0})
    lo, hi = np.array(cfg.plant.q0) - 0.2, np.array(cfg.plant.q0) + 0.2
    par = sample_parameters(cfg, 3, {"m0": (0.0, 0.5), "I0": (0.0, 0.3), "q0": (lo, hi),
                                     "z_dot0": ([0.0, 0.0], [0.6, 0.6])}, seed=7)
    assert np.allclose(par["z0"][:, 1], par["q0"][:, 2])
    batch = run_batch(cfg, par)
    assert len(batch) == 3
    for j, s in enumerate(batch):
        single_cfg = load_config(scenario=scenario, overrides={
            "run.duration": 3.0, "plant.m0": float(par["m0"][j]), "plant.I0": float(par["I0"][j]),
            "plant.q0": par["q0"][j].tolist(), "plant.z0": par["z0"][j].tolist(),
            "plant.z_dot0": par["z_dot0"][j].tolist()})
        single = summarize(run_closed_loop(single_cfg), scenario, 0.0)
        assert s["error"] is None and s["run"] == j
        for key in SUMMARY_KEYS:
            if key in ("wall_time_s", "scenario"):
                continue
            if single[key] is None:          # e1_norm_at_10s of a run shorter than 10 s
                assert s[key] is None, key
                continue
            assert s[key] == pytest.approx(single[key], rel=1e-9, abs=1e-15), key
    # the runs really differ
    assert len({round(s["e1_norm_final"], 12) for s in batch}) == 3


def test_batch_reports_singular_runs_and_keeps_the_others():
    cfg = load_config(scenario="paper", overrides={"run.duration": 1.0})
    par = {"q0": [[-1.0, 0.0, 0.5], [-1.0, 0.0, 1e-3]], "z0": [[0.5, 0.5], [0.5, 1e-3]]}
    res = run_batch(cfg, par)
    assert res[0]["error"] is None and res[0]["samples"] == 1000
    assert res[1]["error"].startswith("SingularInputMatrixError at t = 0 s") and res[1]["samples"] == 0


def test_batch_bad_parameters():
    cfg = load_config(overrides={"run.duration": 0.1})
    with pytest.raises(InvalidInputError, match="parameters.q0"):
        run_batch(cfg, {"q0": np.zeros((4, 2))})
    with pytest.raises(InvalidInputError, match="unknown key"):
        run_batch(cfg, {"mass": [1.0]})
    with pytest.raises(InvalidInputError, match="non-finite"):
        run_batch(cfg, {"m0": [0.1, np.nan]})


def test_batch_rejects_a_heading_of_z0_that_is_not_q0s():
    cfg = load_config(overrides={"run.duration": 0.1})
    with pytest.raises(InvalidInputError, match=r"parameters.z0.*run 1"):
        run_batch(cfg, {"q0": [[-1.0, 0.0, 0.5], [-1.0, 0.0, 0.6]]})  # z0 of the config: heading 0.5


def test_batch_summary_of_a_run_stopped_before_10s_matches_the_single_run():
    over = {"reference.type": "constant", "reference.z_d": [2.0, 0.0], "reference.q_d0": [-1.0, 0.0, 0.0],
            "run.duration": 10.5}
    cfg = load_config(overrides=over)
    res = run_batch(cfg)[0]
    assert res["error"].startswith("SingularInputMatrixError")
    with pytest.raises(AffineNHError) as err:
        run_closed_loop(cfg)
    single = summarize(err.value.partial, "paper", 0.0, cfg.run.control_rate_hz, cfg.run.duration)
    assert res["samples"] == single["samples"] < 10000
    for key in SUMMARY_KEYS:
        if single[key] is None:
            assert res[key] is None, key
        elif key not in ("wall_time_s", "scenario", "samples"):
            assert res[key] == pytest.approx(single[key], rel=1e-9, abs=1e-15), key


def test_batch_run_with_an_overflowing_multiplier_is_reported_diverged():
    cfg = load_config(overrides={"run.duration": 0.5})
    res = run_batch(cfg, {"z_dot0": [[0.5, 0.5], [1e200, 1e200]]})
    assert res[0]["error"] is None and res[0]["samples"] == 500
    assert res[1]["error"].startswith("diverged at t = 0 s") and res[1]["samples"] == 0
    assert np.isfinite(res[1]["e_lambda_max_abs"])
