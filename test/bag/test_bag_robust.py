"""The flags of the robust options through a bag: simulate.sh --bag with the vessel defaults under
saturation writes ControllerStatus.saturated / adaptation_frozen, analyze.sh reads them back row for
row and plots them (fig6_saturation_adaptation.png)."""

from __future__ import annotations

import subprocess

import numpy as np

from bag_helpers import REPO
from affine_nh_bag.analysis import read_rows
from affine_nh_core.closed_loop import Timeseries


def test_saturation_and_frozen_flags_survive_the_bag_and_are_plotted(tmp_path):
    out = tmp_path / 'run'
    result = subprocess.run([str(REPO / 'scripts' / 'simulate.sh'), '--config', str(REPO / 'config' / 'vessel.yaml'),
                             '--duration', '8', '--set', 'controller.tau_limit=[2.0, 0.5]', '--out', str(out),
                             '--bag', '--quiet'], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    offline = Timeseries.load_npz(out / 'timeseries.npz')
    assert offline.tau_saturated.any() and offline.adaptation_frozen.any()
    assert (out / 'fig6_saturation_adaptation.png').is_file()
    rows = read_rows(out / 'bag').timeseries
    assert np.array_equal(rows.tau_saturated, offline.tau_saturated)
    assert np.array_equal(rows.adaptation_frozen, offline.adaptation_frozen)
    analyzed = tmp_path / 'analyzed'
    result = subprocess.run([str(REPO / 'scripts' / 'analyze.sh'), str(out / 'bag'), '--out', str(analyzed)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert (analyzed / 'fig6_saturation_adaptation.png').stat().st_size > 10000
