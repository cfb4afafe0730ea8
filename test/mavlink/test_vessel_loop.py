"""The MAVLink loop as `scripts/run_sim.sh --plant mavlink` runs it (bridge + emulator with 20 ms thruster
lag, 50 Hz telemetry) with the vessel defaults of config/vessel.yaml: the error settles and Theta_hat stays
put. CI runs 40 s: Theta_hat within theta_hat_max, tau within tau_limit, the median ||e1|| of the last 10 s
30x below the start, the adaptation frozen in 30 % of those periods or more (a shared machine's load makes the
realtime loop lose periods; docs/vehicle-bridge.md). AFFINE_NH_VESSEL_RUN_S=120 runs the issue's acceptance
run (||e1|| 100x down on the median of the last 20 s, Theta_hat within 2 % over the last 60 s), whose figures
are in docs/vehicle-bridge.md."""
from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]
DURATION = float(os.environ.get("AFFINE_NH_VESSEL_RUN_S", "40"))
ERROR_WINDOW, THETA_WINDOW = (20.0, 60.0) if DURATION >= 120.0 else (10.0, 20.0)


def test_vessel_defaults_through_the_bridge_settle_and_stop_adapting(ros_domain, tmp_path):
    from affine_nh_bag.analysis import read_rows

    load_before = os.getloadavg()
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain))
    out = tmp_path / "run"
    proc = subprocess.Popen(["bash", str(REPO / "scripts" / "run_sim.sh"), "--plant", "mavlink", "--duration",
                             str(DURATION), "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env, start_new_session=True)
    try:
        output, _ = proc.communicate(timeout=DURATION + 150)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, output
    assert "config_file:=" + str(REPO / "config" / "vessel.yaml") in output   # the vessel defaults by default
    rows = read_rows(out / "bag")
    ts = rows.timeseries
    ok = np.isfinite(ts.e1_norm)
    t, e1, theta = ts.t[ok], ts.e1_norm[ok], ts.theta_hat[ok]
    assert t[-1] > DURATION - 1.0, f"controller OK periods end at {t[-1]:.1f} s of {DURATION:g} s: {rows.notes}"
    last = e1[t >= t[-1] - ERROR_WINDOW]
    theta_20 = theta[np.argmin(np.abs(t - (t[-1] - THETA_WINDOW)))]
    change = abs(theta[-1] - theta_20) / theta_20
    print(f"\nvessel defaults through the bridge, {DURATION:g} s: ||e1(0)|| = {e1[0]:.3f}, median over the last "
          f"{ERROR_WINDOW:g} s {np.median(last):.2e} ({e1[0] / np.median(last):.0f}x), max {last.max():.2e}; Theta_hat "
          f"{theta_20:.4f} -> {theta[-1]:.4f} over the last {THETA_WINDOW:g} s ({100 * change:.2f} %); frozen in "
          f"{100 * np.nanmean(ts.adaptation_frozen):.0f} % of the periods; load average {load_before[0]:.1f} before, "
          f"{os.getloadavg()[0]:.1f} after; {rows.notes}")
    theta_max = 3.0                                                   # config/vessel.yaml
    assert np.all(theta <= theta_max) and np.all(np.abs(ts.tau[ok]) <= [10.0, 3.0])   # projection, tau_limit
    if DURATION >= 120.0:                                             # the acceptance run
        assert np.median(last) <= e1[0] / 100.0
        assert change < 0.02
    else:   # CI: settled well below the start and adaptation mostly frozen at the end
        assert np.median(last) <= e1[0] / 30.0
        assert np.nanmean(ts.adaptation_frozen[ok][t >= t[-1] - ERROR_WINDOW]) >= 0.3
    assert (out / "fig6_saturation_adaptation.png").is_file()        # the analysis plots the flags
