"""scripts/bench_ros.sh in its short mode: it runs end to end and prints every figure with its baseline
(no speed is asserted: the figures are the lead's to judge on a quiet machine)."""
from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]


def test_bench_ros_short_mode_prints_its_figures(ros_domain, tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain))
    proc = subprocess.run([str(REPO / "scripts" / "bench_ros.sh"), "--duration", "2", "--lockstep-duration", "1",
                           "--round-trips", "300", "--out", str(tmp_path)], env=env, capture_output=True, text=True,
                          timeout=300, start_new_session=True)
    out = proc.stdout + proc.stderr
    print(proc.stdout)
    assert proc.returncode == 0, out
    assert re.search(r"\[baseline\] empty rclpy timer at 1 kHz .*% > 1\.5 ms; p50 [0-9.]+ ms", out), out
    assert re.search(r"\[baseline\] publish -> echo process -> receive .*p99 [0-9.]+ ms", out), out
    assert re.search(r"\[realtime\] 1 kHz for 2 s \(trigger timer\): \d+ control periods .*% longer than 1\.5 ms", out), out
    assert re.search(r"\[realtime\] state-to-command latency at the plant \(\d+ commands\): p50 [0-9.]+ ms", out), out
    assert re.search(r"\[lockstep\] 1 kHz, 1 s simulated in [0-9.]+ s wall: [0-9.]+ simulated s per wall s", out), out
    assert re.search(r"\[baseline\] the same on the nodes. LeanExecutor, no work \(\d+ back to back\): p50 [0-9.]+ ms, "
                     r"p99 [0-9.]+ ms.*; one per period at 1 kHz \(\d+\): p50 [0-9.]+ ms, p99 [0-9.]+ ms", out), out
    assert "ROS/offline" in out and "ROS/bound" in out and "ROS/floor" in out
    # the same runs as one process (affine_nh_bringup suite), compared in the same run
    assert re.search(r"\[realtime, one process\] 1 kHz for 2 s \(trigger timer\): \d+ control periods", out), out
    assert re.search(r"\[realtime, one process\] state-to-command latency at the plant \(\d+ commands\)", out), out
    assert re.search(r"\[lockstep, one process\] 1 kHz, 1 s simulated in [0-9.]+ s wall", out), out
    assert re.search(r"\[one vs three\] lock-step: [0-9.]+ against [0-9.]+ simulated s per wall s "
                     r"\(one/three = [0-9.]+\)", out), out


def test_bench_ros_without_out_leaves_no_temporary_directory(ros_domain, tmp_path):
    """Without --out the logs went to a temporary directory that was never removed (one per run in /tmp)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain), TMPDIR=str(tmp_path))
    proc = subprocess.run([str(REPO / "scripts" / "bench_ros.sh"), "--duration", "1", "--lockstep-duration", "1",
                           "--round-trips", "100", "--scheduling", "off"], env=env, capture_output=True, text=True,
                          timeout=300, start_new_session=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "removed at the end unless the benchmark fails" in proc.stdout, proc.stdout
    assert not list(tmp_path.glob("affine_nh_bench_ros_*")), list(tmp_path.iterdir())


def test_bench_ros_sigterm_mid_run_exits_143_quietly_and_leaves_nothing(tmp_path):
    """SIGTERM in the real-time run gave two chained RCLError tracebacks (rclpy's handler shut the context
    down under the benchmark) (issue 10 trial); in the user's environment (no ROS_DOMAIN_ID)."""
    import signal
    import time
    import uuid

    from helpers import assert_no_orphans
    marker = uuid.uuid4().hex
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["AFFINE_NH_TEST_MARKER"] = marker
    log = tmp_path / "bench.log"
    proc = subprocess.Popen([str(REPO / "scripts" / "bench_ros.sh"), "--duration", "120", "--lockstep-duration", "1",
                             "--round-trips", "300", "--scheduling", "off", "--out", str(tmp_path / "logs")],
                            env=env, stdout=open(log, "wb"), stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 200
        while "[baseline] the same on the nodes' LeanExecutor" not in log.read_text(errors="replace"):
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text(errors="replace")
            time.sleep(0.2)
        time.sleep(3)                                  # inside the real-time run, its nodes up
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    out = log.read_text(errors="replace")
    assert rc == 143, out
    assert "bench_ros: interrupted (SIGTERM)" in out and "Traceback" not in out and "RCLError" not in out, out
    assert_no_orphans(marker, log)


@pytest.mark.parametrize("args, says", [
    (["--duration", "1e9"], "--duration 1e+09: run.duration: 1e+09 s at 1000 Hz"),
    (["--lockstep-duration", "1e12"], "--lockstep-duration 1e+12: run.duration: exceeds the range of ROS time stamps"),
    (["--duration", "nan"], "--duration must be a finite number of seconds > 0, got nan"),
    (["--lockstep-duration", "-1"], "--lockstep-duration must be a positive number of seconds, got -1.0"),
    (["--round-trips", "0"], "--round-trips must be an integer >= 1, got 0"),
    (["--out", "/dev/null/logs"], "--out /dev/null/logs: cannot create the directory"),
])
def test_bench_ros_refuses_durations_it_cannot_hold_up_front(args, says):
    """A duration whose samples cannot fit in memory (or in ROS stamps) is exit 2 before anything starts
    (issue 10 trial, item 34: --duration 1e9 ran until killed); no ROS_DOMAIN_ID set."""
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    res = subprocess.run([str(REPO / "scripts" / "bench_ros.sh"), *args], capture_output=True, text=True,
                         timeout=120, env=env)
    assert res.returncode == 2, res.stdout + res.stderr
    assert says in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert "[baseline]" not in res.stdout, res.stdout
