"""Smaller items of issue 10 (item 9), as a user meets them: summary.json of a run shorter than 10 s,
the median |e1| of the final second beside the last sample, figure legends that name the components, the
trajectory caption, and README/docs that cite the paper by title and name no path of a build machine."""
from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from affine_nh_core.closed_loop import summarize
from affine_nh_core.config import build_model, load_config
from affine_nh_core.closed_loop import run_closed_loop

REPO = Path(__file__).resolve().parents[2]


def test_summary_of_a_run_shorter_than_10s(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    res = subprocess.run(["bash", str(REPO / "scripts" / "simulate.sh"), "--duration", "3", "--rate", "200",
                          "--out", str(tmp_path / "run")], capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 0, res.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["e1_norm_at_10s"] is None                  # not the final value
    assert summary["e1_norm_final_median_1s"] > 0 and "at 10 s" not in res.stderr


def test_median_of_the_final_second_is_robust_to_one_odd_last_sample():
    ts = run_closed_loop(load_config(overrides={"run.duration": 12.0, "run.control_rate_hz": 100.0}))
    clean = summarize(ts, "paper", 0.0)
    ts.e1[-1] *= 4.0                                          # a partial last telemetry sample
    odd = summarize(ts, "paper", 0.0)
    assert odd["e1_norm_final"] == pytest.approx(4.0 * clean["e1_norm_final"])
    # the median of the final second moves by one rank at most, not by the jump
    assert odd["e1_norm_final_median_1s"] == pytest.approx(clean["e1_norm_final_median_1s"], rel=0.05)
    assert clean["e1_norm_at_10s"] is not None


def test_legends_name_the_components_and_the_caption_says_z_not_q(tmp_path, monkeypatch):
    from affine_nh_core import plots
    texts = {}
    save = Figure.savefig

    def record(fig, path, *args, **kwargs):
        legends = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
        texts[Path(path).name] = legends + [t.get_text() for t in fig.texts]
        return save(fig, path, *args, **kwargs)
    monkeypatch.setattr(Figure, "savefig", record)
    cfg = load_config(overrides={"run.duration": 1.0, "run.control_rate_hz": 100.0})
    ts = run_closed_loop(cfg)
    plots.plot_paper_figures(ts, out_dir=tmp_path)
    plots.plot_trajectory(ts, tmp_path / "trajectory.png", stream=build_model(cfg).stream)
    assert "s (arc length) [m]" in texts["fig2_e1.png"] and r"$\theta$ (heading) [rad]" in texts["fig2_e1.png"]
    assert r"$\dot s$ (arc-length rate) [m/s]" in texts["fig3_e1_dot.png"]
    assert not any(re.search(r"e_\{1,\d\}", t) for t in texts["fig2_e1.png"] + texts["fig3_e1_dot.png"])
    caption = " ".join(texts["trajectory.png"])
    assert "tracks z" in caption and "not the position q" in caption and "downstream" in caption


def test_readme_and_docs_cite_the_paper_by_title_and_name_no_build_machine_path():
    title = "Adaptive motion/force control of nonholonomic mechanical systems with"
    readme = (REPO / "README.md").read_text()
    assert title in readme.replace("\n", " ")
    for path in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        text = path.read_text()
        assert not re.search(r"/work/|shared/paper|shared/notes", text), path
