"""A run too long to hold in memory is refused by run_sim.sh before any node starts (exit 2, one message
naming run.duration), and a node never allocates the whole run: trajectory_node serves a 1e9 s run."""
from __future__ import annotations

import os
import re
import subprocess
import uuid

import pytest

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
