"""Sizes that cannot be run are refused up front, exit 2, one message naming the key (issue 10, item 4):
the memory of what holds the whole run against the memory there is, substeps per period, samples."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from affine_nh_core.batch import run_batch
from affine_nh_core.config import build_model, build_reference, load_config
from affine_nh_core.errors import ConfigError
from affine_nh_core import reference as references

SIMULATE = Path(__file__).resolve().parents[2] / "scripts" / "simulate.sh"


@pytest.mark.parametrize("args, named", [
    (["--duration", "1e9"], "run.duration: 1e+09 s at 1000 Hz (1000000000000 samples) needs about"),
    (["--duration", "1e12"], "run.duration: exceeds the range of ROS time stamps"),
    (["--set", "run.integrator_dt=1e-12"], "run.integrator_dt: gives 1e+09 RK4 substeps per control period"),
    (["--rate", "1e12"], "run.control_rate_hz: gives a period below 1 ns"),
    # a delay line of 1e303 commands: simulate.sh hung until memory ran out (issue 10 trial)
    (["--set", "run.actuation_delay=1e300"], "run.actuation_delay: is 1e+303 control periods at 1000 Hz"),
])
def test_simulate_refuses_a_run_that_cannot_fit(tmp_path, args, named):
    out = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    res = subprocess.run(["bash", str(SIMULATE), "--out", str(out), *args], capture_output=True, text=True,
                         timeout=60, env=env, stdin=subprocess.DEVNULL)
    assert res.returncode == 2, res.stderr
    assert named in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr       # one message
    assert not out.exists()


def test_batch_refuses_more_memory_than_there_is():
    cfg = load_config(overrides={"run.duration": 1e9})
    with pytest.raises(ConfigError, match=r"run.duration: .* needs about .* of memory for a batch of 2 runs"):
        run_batch(cfg, {"m0": [0.1, 0.2]})
    with pytest.raises(ConfigError, match=r"runs: .* for a batch of 10000000000 runs"):
        from affine_nh_core.resources import check_run_size
        check_run_size(load_config(overrides={"run.duration": 0.01}), "batch", runs=10 ** 10)


def test_reference_grid_is_bounded_and_equals_the_whole_run():
    """trajectory_node's grid for a run of 1e9 s: no allocation of the run, the values of desired_path."""
    cfg = load_config(overrides={"run.duration": 25.0})
    model, ref = build_model(cfg), build_reference(cfg)
    times = cfg.control_period * np.arange(cfg.samples)
    whole = references.desired_path(model, ref, cfg.reference.q_d0, times)
    grid = references.ReferenceGrid(model, ref, cfg.reference.q_d0, cfg.control_period, 10 ** 12)
    block = references.GRID_BLOCK
    for k in (0, 1, block - 1, block, 2 * block + 5, 1, cfg.samples - 1):
        sample, q_d = grid.row(k)
        assert np.array_equal(q_d, whole[k]), k
        assert np.array_equal(sample.z_d, ref.evaluate(times)[0][k]), k
    assert len(grid._cache) <= grid.CACHED_BLOCKS
