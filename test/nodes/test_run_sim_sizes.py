"""A run too long to hold in memory is refused by run_sim.sh before any node starts (exit 2, one message
naming run.duration), and a node never allocates the whole run: trajectory_node serves a 1e9 s run. The shortest
run, one sample, has its duration and rate in summary.json."""
from __future__ import annotations

import json
import os
import re
import subprocess
import uuid

import pytest
import yaml

from test_run_sim import RUN_SIM, assert_no_orphans

pytestmark = pytest.mark.ros


def test_run_sim_refuses_a_run_whose_analysis_cannot_fit(tmp_path):
    out, marker = tmp_path / "run", uuid.uuid4().hex
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}   # the user's environment
    env["AFFINE_NH_TEST_MARKER"] = marker
    (tmp_path / "none").touch()      # assert_no_orphans shows this "log" if anything is left
    try:  # (before the fix, it ran: whatever it started is killed by assert_no_orphans)
        res = subprocess.run([str(RUN_SIM), "--out", str(out), "--duration", "1e9"], capture_output=True, text=True,
                             timeout=120, env=env, stdin=subprocess.DEVNULL)
    finally:
        assert_no_orphans(marker, tmp_path / "none")
    assert res.returncode == 2, res.stdout + res.stderr
    assert re.search(r"run_sim.sh: run.duration: 1e\+09 s at 1000 Hz \(1000000000000 samples\) needs about .* of "
                     r"memory for the analysis of the recorded bag, and .* is available", res.stderr), res.stderr
    assert "Traceback" not in res.stderr and "started" not in res.stdout, res.stdout + res.stderr
    assert not out.exists()


def test_trajectory_node_serves_a_run_of_1e9_s_in_bounded_memory(ros_process):
    node = ros_process("affine_nh_controller", "trajectory_node", "--ros-args", "-p", "mode:=realtime",
                       "-p", "run.duration:=1e9", "-p", "start_on_first_state:=false")
    node.wait_for_output(r"1000000000000 samples over 1e\+09 s", 60)
    node.wait_for_output(r"desired_path shows the first 200 s of the run", 5)
    rss_kb = int(re.search(r"VmRSS:\s+(\d+)", open(f"/proc/{node.pid}/status").read()).group(1))
    assert rss_kb < 1_000_000, rss_kb          # the whole run's table would be ~ 1e12 x 100 B
    assert node.running, node.describe()
    assert node.stop() == 0, node.describe()


def test_a_one_sample_run_has_its_duration_and_its_scenario_is_checked(tmp_path):
    """run_sim.sh --duration 0.001 (one period): summary.json said "duration_s": null, "control_rate_hz": null,
    where simulate.sh says 0.001 and 1000 (issue 10 trial 5, N-14); the bag now records the run's rate and
    scenario, and analyze.sh --scenario paper_heading_b of that paper bag is refused (N-9: it exited 0 with the
    wrong label). In the user's environment: no ROS_DOMAIN_ID set."""
    out, marker = tmp_path / "run", uuid.uuid4().hex
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["AFFINE_NH_TEST_MARKER"] = marker
    (tmp_path / "none").touch()
    try:
        res = subprocess.run([str(RUN_SIM), "--out", str(out), "--duration", "0.001"], capture_output=True, text=True,
                             timeout=240, env=env, stdin=subprocess.DEVNULL)
    finally:
        assert_no_orphans(marker, tmp_path / "none")
    assert res.returncode == 0, res.stdout + res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["samples"], summary["duration_s"], summary["control_rate_hz"]) == (1, 0.001, 1000.0), summary
    assert summary["scenario"] == "paper", summary
    custom = yaml.safe_load((out / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    assert (custom["affine_nh.run_scenario"], custom["affine_nh.run_control_rate_hz"]) == ("paper", "1000.0"), custom
    analyzed = subprocess.run([str(RUN_SIM.parent / "analyze.sh"), str(out / "bag"), "--out", str(tmp_path / "a"),
                               "--scenario", "paper_heading_b"], capture_output=True, text=True, timeout=240, env=env)
    assert analyzed.returncode == 2, analyzed.stdout + analyzed.stderr
    assert analyzed.stderr == (f"analyze.sh: error: {out / 'bag'}: recorded as the scenario paper, but the configuration "
                               "(--scenario/--config) is paper_heading_b; leave both out to use the bag's own, or name "
                               "paper\n"), analyzed.stderr
