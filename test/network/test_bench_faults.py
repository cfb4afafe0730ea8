"""scripts/bench_faults.sh's failure paths (issue 10, trial 3 item 48): a bad option is exit 2 before any
host is made, and SIGTERM or Ctrl-C mid-scenario end it with one line (143/130), no traceback, no process
and no network namespace left. In the user's environment: no ROS_DOMAIN_ID, stderr read."""
from __future__ import annotations

import os
import signal
import subprocess
import time
import uuid

import pytest

from helpers import assert_no_orphans
from netns_hosts import REPO, namespaces, netns_unavailable

pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(netns_unavailable() is not None, reason=str(netns_unavailable()))]
BENCH = REPO / "scripts" / "bench_faults.sh"


def user_env(marker: str | None = None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    if marker:
        env["AFFINE_NH_TEST_MARKER"] = marker
    return env


@pytest.mark.parametrize("args, says", [
    (["--only", "no such fault"], "--only ['no such fault'] matches none of: partition 1 s"),
    (["--out", "FILE"], "--out FILE: exists and is not a directory"),
])
def test_bench_faults_refuses_a_bad_option_up_front(tmp_path, args, says):
    (tmp_path / "FILE").write_text("")
    res = subprocess.run(["bash", str(BENCH), *args], capture_output=True, text=True, timeout=120, env=user_env(),
                         cwd=tmp_path)
    assert res.returncode == 2, res.stdout + res.stderr
    assert says in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert "[bench_faults]" not in res.stdout, res.stdout


@pytest.mark.parametrize("sig, rc, name", [(signal.SIGTERM, 143, "SIGTERM"), (signal.SIGINT, 130, "SIGINT")])
def test_bench_faults_signal_mid_scenario_is_one_line_and_leaves_nothing(tmp_path, sig, rc, name):
    """SIGTERM ended it without a word (Python's default) (issue 10, trial 3 item 48)."""
    marker = uuid.uuid4().hex
    log, out = tmp_path / "bench.log", tmp_path / "out"
    proc = subprocess.Popen(["bash", str(BENCH), "--only", "partition 1 s", "--short", "--out", str(out)],
                            stdout=open(log, "wb"), stderr=subprocess.STDOUT, env=user_env(marker),
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list(out.glob("*/*.log")):          # a node of the scenario started on its host
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text(errors="replace")
            time.sleep(0.1)
        time.sleep(1.0)
        proc.send_signal(sig)
        returncode = proc.wait(timeout=90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert_no_orphans(marker, log)
    text = log.read_text(errors="replace")
    assert returncode == rc, text
    assert f"bench_faults.sh: interrupted ({name}); the table is not printed; outputs in {out}" in text, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert namespaces(f"t{proc.pid}") == [], text
