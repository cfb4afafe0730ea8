"""scripts/bench_core.sh's failure paths (issue 10, trial 3 item 48): every option checked up front
(exit 2, one message naming it, nothing run), and Ctrl-C / SIGTERM end it with one line, no traceback.
In the user's environment: no ROS_DOMAIN_ID, stderr read."""
from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BENCH = REPO / "scripts" / "bench_core.sh"


def user_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.mark.parametrize("args, says", [
    (["--repeat", "0"], "--repeat must be an integer >= 1, got 0"),          # was ValueError: min() arg is empty
    (["--repeat", "-3"], "--repeat must be an integer >= 1, got -3"),
    (["--batch-runs", "-1"], "--batch-runs must be an integer >= 1, got -1"),  # was not checked up front
    (["--batch-runs", "0"], "--batch-runs must be an integer >= 1, got 0"),
    (["--batch-duration", "nan"], "--batch-duration must be a finite number of seconds > 0, got nan"),
    (["--batch-duration", "inf"], "--batch-duration must be a finite number of seconds > 0, got inf"),
    (["--batch-duration", "0"], "--batch-duration must be a positive number of seconds, got 0.0"),
    (["--batch-runs", "1000000000"], "--batch-runs 1000000000 --batch-duration 20: "),   # memory, before the run
    (["--repeat", "two"], "argument --repeat: invalid int value: 'two'"),
])
def test_bench_core_refuses_a_bad_option_up_front(args, says):
    res = subprocess.run(["bash", str(BENCH), *args], capture_output=True, text=True, timeout=120, env=user_env())
    assert res.returncode == 2, res.stdout + res.stderr
    assert says in res.stderr, res.stderr
    assert "usage: bench_core.sh" in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert "[bench_core]" not in res.stdout, res.stdout       # nothing ran


@pytest.mark.parametrize("sig, rc, name", [(signal.SIGINT, 130, "SIGINT"), (signal.SIGTERM, 143, "SIGTERM")])
def test_bench_core_signal_mid_run_is_one_line(tmp_path, sig, rc, name):
    """Ctrl-C gave a KeyboardInterrupt traceback and SIGTERM ended it without a word."""
    log = tmp_path / "bench.log"
    proc = subprocess.Popen(["bash", str(BENCH), "--repeat", "50"], stdout=open(log, "wb"),
                            stderr=subprocess.STDOUT, env=user_env(), start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while "[bench_core] paper scenario" not in log.read_text(errors="replace"):
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text(errors="replace")
            time.sleep(0.1)
        time.sleep(0.5)                                   # inside the timed runs
        proc.send_signal(sig)
        assert proc.wait(timeout=60) == rc, log.read_text(errors="replace")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    out = log.read_text(errors="replace")
    assert f"bench_core: interrupted ({name}); nothing measured is reported" in out, out
    assert "Traceback" not in out and "KeyboardInterrupt" not in out, out
