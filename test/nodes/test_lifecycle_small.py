"""Small items of the lifecycle client and scripts/lifecycle.sh as a user meets them (issue 10, trial 2):
no ROS_DOMAIN_ID set unless the test is about it, stderr read, nothing left behind.

- item 22: a second signal while the client tears down (Ctrl-C to run_sim.sh's group, then run_sim.sh's own
  SIGTERM to it) put a KeyboardInterrupt traceback into logs/lifecycle.err; run_sim.sh's escalation line
  names the node that is still running
"""
from __future__ import annotations

import os
import re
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


def _catches_sigterm(pid: int, timeout: float = 60) -> None:
    """Until the process has its own SIGTERM handler (SigCgt in /proc): before it, SIGTERM just kills it."""
    deadline = time.monotonic() + timeout
    while True:
        caught = next(line for line in Path(f"/proc/{pid}/status").read_text().splitlines() if line.startswith("SigCgt"))
        if int(caught.split()[1], 16) >> (signal.SIGTERM - 1) & 1:
            return
        assert time.monotonic() < deadline, f"pid {pid} never installed a SIGTERM handler"
        time.sleep(0.01)


def test_sigint_then_sigterm_while_waiting_exits_130_without_a_traceback(ros_domain, tmp_path):
    """What run_sim.sh does on Ctrl-C during the start-up transitions: the terminal's SIGINT reaches the
    client, then run_sim.sh's trap sends it SIGTERM; the second signal arrived during node.destroy_node()."""
    proc = lifecycle_process("/affine_nh/controller_node", "configure", "activate", domain_id=ros_domain,
                             timeout=30, log_path=tmp_path / "lifecycle.log")
    try:
        _catches_sigterm(proc.pid)
        time.sleep(1.5)                       # waiting for the (absent) node's services
        os.kill(proc.pid, signal.SIGINT)
        os.kill(proc.pid, signal.SIGTERM)
        rc = proc.wait(30)
    finally:
        proc.stop()
    assert rc == 130, proc.describe()
    assert "Traceback" not in proc.output() and "KeyboardInterrupt" not in proc.output(), proc.describe()


def test_ctrl_c_of_lifecycle_sh_says_so(tmp_path):
    """Ctrl-C of lifecycle.sh waiting for a node ended it, exit 130, without a word (issue 10 trial 7). In the
    user's environment; the terminal signals the whole group."""
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    proc = subprocess.Popen(["bash", str(LIFECYCLE_SH), "--domain", "58", "--timeout", "30", "controller_node",
                             "configure"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        time.sleep(3.0)                       # waiting for the (absent) node
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert err == "lifecycle.sh: interrupted (SIGINT); the transitions printed above were made, no other\n", err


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
    for sig in ("SIGINT", "SIGTERM"):
        assert re.search(rf"nodes still running after {sig}: controller_node \(pid \d+\); escalating", out), out
    assert "Traceback" not in (tmp_path / "run" / "logs" / "lifecycle.err").read_text()
    assert_no_orphans(marker, stderr)


# ---- item 3: the auto-picked domain: the user's own run first, and named ----------------------------
def _hold(lock_dir: Path, domain: int, owner_pid: int, out: str) -> subprocess.Popen:
    """A run_sim.sh-style lock on `domain` (held by a flock process) naming `owner_pid` as its run."""
    path = lock_dir / f"run_sim-{domain}.lock"
    path.write_text(f"pid {owner_pid}: run_sim.sh --out {out}\n")
    holder = subprocess.Popen(["flock", "-o", str(path), "sleep", "60"],   # -o: the lock dies with flock
                              start_new_session=True)
    deadline = time.monotonic() + 10
    while subprocess.run(["flock", "-n", str(path), "true"]).returncode == 0:
        assert time.monotonic() < deadline, "the lock was never taken"
        time.sleep(0.02)
    return holder


def test_lifecycle_sh_prefers_the_users_own_run_and_names_it(tmp_path):
    lock_dir = tmp_path / "locks"
    lock_dir.mkdir()
    other = subprocess.Popen(["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", "sleep", "60"])
    mine = subprocess.Popen(["sleep", "60"])
    holders = [_hold(lock_dir, 41, other.pid, "/other/out"), _hold(lock_dir, 42, mine.pid, "/mine/out")]
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["AFFINE_NH_DOMAIN_DIR"] = str(lock_dir)
    try:
        got = subprocess.run(["bash", str(LIFECYCLE_SH), "--timeout", "1", "controller_node", "get"], env=env,
                             capture_output=True, text=True, timeout=60)
        assert got.stderr.startswith(f"lifecycle.sh: using ROS_DOMAIN_ID=42 of run_sim.sh PID {mine.pid} "
                                     "(--out /mine/out); --domain ID chooses another\n"), got
        assert "ROS_DOMAIN_ID=42" in got.stderr.splitlines()[-1], got      # and it looked there
        os.killpg(holders.pop().pid, signal.SIGKILL)
        mine.kill()
        time.sleep(0.2)
        got = subprocess.run(["bash", str(LIFECYCLE_SH), "--timeout", "1", "controller_node", "get"], env=env,
                             capture_output=True, text=True, timeout=60)
        assert got.stderr.startswith(f"lifecycle.sh: using ROS_DOMAIN_ID=41 of run_sim.sh PID {other.pid} "
                                     "(--out /other/out, a run of user nobody, not yours)"), got
        assert "Traceback" not in got.stderr
    finally:
        for proc in holders:
            os.killpg(proc.pid, signal.SIGKILL)
        for proc in [other, mine]:
            proc.kill()
            proc.wait()


def test_lifecycle_sh_with_two_runs_of_yours_names_each_runs_out(tmp_path):
    """Two runs of this user: no pick, exit 2, and each domain with its run's --out, to choose from (it gave
    the domains alone: issue 10 trial 4, P1-25)."""
    lock_dir = tmp_path / "locks"
    lock_dir.mkdir()
    mine = [subprocess.Popen(["sleep", "60"]) for _ in range(2)]
    holders = [_hold(lock_dir, 41, mine[0].pid, "/a/out"), _hold(lock_dir, 42, mine[1].pid, "/b/out")]
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["AFFINE_NH_DOMAIN_DIR"] = str(lock_dir)
    try:
        got = subprocess.run(["bash", str(LIFECYCLE_SH), "controller_node", "get"], env=env,
                             capture_output=True, text=True, timeout=60)
    finally:
        for proc in holders:
            os.killpg(proc.pid, signal.SIGKILL)
        for proc in mine:
            proc.kill()
            proc.wait()
    assert got.returncode == 2, got
    assert got.stderr == ("lifecycle.sh: 2 runs of yours are on this machine (ROS_DOMAIN_ID 41 (run_sim.sh --out "
                          "/a/out); 42 (run_sim.sh --out /b/out)): choose one with --domain ID\n"), got


# ---- item 4: one usage, the shell's, and one line naming the bad option --------------------------
@pytest.mark.parametrize("args, said", [
    (["controller_node", "get", "--timeout", "abc"], "--timeout must be a finite number of seconds > 0, got 'abc'"),
    (["--timeout=-1", "controller_node", "get"], "--timeout must be a finite number of seconds > 0, got '-1'"),
    # 1e400 is inf to awk and Python: it was accepted, then a silent wait for ever (issue 10 trial 6, N-29)
    (["--timeout", "1e400", "controller_node", "get"], "--timeout must be a finite number of seconds > 0, got '1e400'"),
    (["controller_node", "get", "--namespace", "affine_nh"],
     "--namespace must be an absolute ROS namespace such as /affine_nh, got 'affine_nh'"),
])
def test_lifecycle_sh_bad_option_values_get_the_shells_usage(args, said):
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    got = subprocess.run(["bash", str(LIFECYCLE_SH), "--domain", "57", *args], env=env, capture_output=True,
                         text=True, timeout=60)
    assert got.returncode == 2, got
    assert got.stderr == (f"lifecycle.sh: {said}\nusage: scripts/lifecycle.sh [--domain ID] [--namespace NS] "
                          "[--timeout S] NODE get|configure|activate|deactivate|cleanup|shutdown (--help for more)\n"), got


# ---- item 13: no Fast DDS noise from the lifecycle client ------------------------------------------
def _client_with_a_dead_shm_port(ros_domain: int, env: dict) -> subprocess.CompletedProcess:
    """The client started while the lowest unheld Fast DDS shared-memory ports (/dev/shm/fastrtps_portN, one pool
    for the machine) have their lock held but no segment: the state a live participant is left in when another
    one removed its segment after a failed health check. (For the ~2 s of the call, other participants that
    start on this machine print that line once too.)"""
    import fcntl
    fds, n = [], 7000
    while len(fds) < 16:   # the 16 lowest ports nobody holds (free or stale): the first ones the client tries
        fd = os.open(f"/dev/shm/fastrtps_port{n}_el", os.O_RDONLY | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fds.append(fd)
            Path(f"/dev/shm/fastrtps_port{n}").unlink(missing_ok=True)   # a stale segment: its owner is gone
        except BlockingIOError:
            os.close(fd)
        n += 1
    try:
        return subprocess.run(["bash", str(LIFECYCLE_SH), "--domain", str(ros_domain), "--timeout", "1",
                               "controller_node", "get"], env=env, capture_output=True, text=True, timeout=60)
    finally:
        for fd in fds:
            os.close(fd)


def test_lifecycle_sh_prints_no_fast_dds_shared_memory_error(ros_domain, tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    own = tmp_path / "own_profiles.xml"        # a profiles file of the user's: kept, and Fast DDS's log with it
    own.write_text((REPO / "config" / "fastdds_profiles.xml").read_text())
    seen = _client_with_a_dead_shm_port(ros_domain, dict(env, FASTRTPS_DEFAULT_PROFILES_FILE=str(own)))
    assert "RTPS_TRANSPORT_SHM" in seen.stdout + seen.stderr, seen     # the noise is reproduced
    got = _client_with_a_dead_shm_port(ros_domain, env)
    assert got.returncode == 1, got
    assert got.stdout == "", got
    assert got.stderr.startswith("lifecycle.sh: node /affine_nh/controller_node not found on the graph within 1 s"), got
    assert "RTPS_TRANSPORT_SHM" not in got.stderr and "\x1b[" not in got.stderr, got
