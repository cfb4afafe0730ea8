"""Small items of the lifecycle client and scripts/lifecycle.sh as a user meets them (issue 10, trial 2):
no ROS_DOMAIN_ID set unless the test is about it, stderr read, nothing left behind.

- item 22: a second signal while the client tears down (Ctrl-C to run_sim.sh's group, then run_sim.sh's own
  SIGTERM to it) put a KeyboardInterrupt traceback into logs/lifecycle.err; run_sim.sh's escalation line
  names the node that is still running
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from helpers import assert_no_orphans, lifecycle_process, marked_processes
from test_run_sim import REPO, RUN_SIM

pytestmark = pytest.mark.ros
LIFECYCLE_SH = REPO / "scripts" / "lifecycle.sh"


def _loaded_rclpy(pid: int, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while b"_rclpy_pybind11" not in Path(f"/proc/{pid}/maps").read_bytes():
        assert time.monotonic() < deadline, f"pid {pid} never loaded rclpy"
        time.sleep(0.01)


def test_sigint_then_sigterm_while_waiting_exits_130_without_a_traceback(ros_domain, tmp_path):
    """What run_sim.sh does on Ctrl-C during the start-up transitions: the terminal's SIGINT reaches the
    client, then run_sim.sh's trap sends it SIGTERM; the second signal arrived during node.destroy_node()."""
    proc = lifecycle_process("/affine_nh/controller_node", "configure", "activate", domain_id=ros_domain,
                             timeout=30, log_path=tmp_path / "lifecycle.log")
    try:
        _loaded_rclpy(proc.pid)
        time.sleep(1.5)                       # waiting for the (absent) node's services
        os.kill(proc.pid, signal.SIGINT)
        os.kill(proc.pid, signal.SIGTERM)
        rc = proc.wait(30)
    finally:
        proc.stop()
    assert rc == 130, proc.describe()
    assert "Traceback" not in proc.output() and "KeyboardInterrupt" not in proc.output(), proc.describe()


def test_ctrl_c_with_a_node_that_ignores_it_names_the_node(tmp_path, monkeypatch):
    """A node that does not end on SIGINT (here stopped, as a hung one) is named in the escalation line."""
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    marker = uuid.uuid4().hex
    stdout, stderr = tmp_path / "run.stdout", tmp_path / "run.stderr"
    run = subprocess.Popen([str(RUN_SIM), "--processes", "three", "--duration", "60", "--no-record", "--out",
                            str(tmp_path / "run")], stdout=open(stdout, "wb"), stderr=open(stderr, "wb"),
                           stdin=subprocess.DEVNULL, env=dict(os.environ, AFFINE_NH_TEST_MARKER=marker),
                           start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while " s of 60 s (" not in stdout.read_text() and run.poll() is None:
            assert time.monotonic() < deadline, stdout.read_text() + stderr.read_text()
            time.sleep(0.1)
        stopped = [pid for pid, cmd in marked_processes(marker) if "/controller_node" in cmd]
        assert stopped, marked_processes(marker)
        for pid in stopped:
            os.kill(pid, signal.SIGSTOP)
        os.killpg(run.pid, signal.SIGINT)
        rc = run.wait(60)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
        for pid, _ in marked_processes(marker):
            os.kill(pid, signal.SIGKILL)
    out = stdout.read_text()
    assert rc == 130, out + stderr.read_text()
    assert "nodes still running after SIGINT (controller_node); escalating" in out, out
    assert "nodes still running after SIGTERM (controller_node); escalating" in out, out
    assert "Traceback" not in (tmp_path / "run" / "logs" / "lifecycle.err").read_text()
    assert_no_orphans(marker, stderr)
