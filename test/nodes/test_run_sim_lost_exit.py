"""Failure paths of run_sim.sh found by the issue 10 trial. A node that dies while run_sim.sh runs a
foreground command is still reported; Ctrl-C during the parameter check exits 130 without a traceback.

bash reaps every child while it waits for a foreground command (show_progress's wc/sed/grep), prints its
job notice (to /dev/null in run_sim.sh) and drops the job; `wait -n PIDS` then never returns it. In the
trial a kill -9 of controller_node in realtime mode gave "run complete" and figures once in two tries. The
test makes the race certain: it holds a foreground child of run_sim.sh stopped while it kills the node.
"""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from test_run_sim_failures import Run, _default_environment, _kill_leftovers  # noqa: F401 (the fixture)

FOREGROUND = {"wc", "sed", "grep", "tail"}   # what run_sim.sh's wait loop runs in the foreground


def _stop_a_foreground_child(pid: int, timeout: float) -> int:
    """SIGSTOP a short-lived foreground child of run_sim.sh (pid) and return its pid: while it is stopped,
    bash waits for it in the foreground."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        except OSError:
            break
        for child in children:
            try:
                if Path(f"/proc/{child}/comm").read_text().strip() not in FOREGROUND:
                    continue
                os.kill(int(child), signal.SIGSTOP)
                time.sleep(0.05)
                fields = Path(f"/proc/{child}/stat").read_text().rsplit(")", 1)[1].split()
            except (OSError, ProcessLookupError):
                continue
            if fields[0] == "T" and int(fields[1]) == pid:
                return int(child)
            os.kill(int(child), signal.SIGCONT)
        time.sleep(0.001)
    raise AssertionError(f"no foreground child of run_sim.sh (pid {pid}) caught in {timeout} s")


def test_a_node_killed_during_a_foreground_command_fails_the_run(tmp_path, monkeypatch):
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--mode", "realtime", "--duration", "30", "--no-record", "--scheduling", "off")
    run.wait_for(" s of 30 s (")   # the plant's first progress line (realtime: t = 1.000 or 1.001 s)
    child = _stop_a_foreground_child(run.proc.pid, 60)
    try:
        controller = run.kill_node("controller_node")
        time.sleep(0.5)   # bash reaps the node while it waits for the stopped child
    finally:
        os.kill(child, signal.SIGCONT)
    rc = run.wait(60)
    assert rc == 1, run.stdout + run.stderr
    assert f"controller_node (pid {controller}) exited with status 137 (killed by SIGKILL)" in run.stderr, run.stderr
    assert "run complete" not in run.stdout and "plant: t = 20" not in run.stdout, run.stdout   # stopped at once
    run.assert_nothing_left()


def _python_child(pid: int, timeout: float) -> int:
    """The pid of run_sim.sh's --set/--config check (python - ... RUN_NODES ...), before any node."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split():
                if b"plant_node,controller_node,trajectory_node" in Path(f"/proc/{child}/cmdline").read_bytes():
                    return int(child)
        except OSError:
            pass
        time.sleep(0.005)
    raise AssertionError(f"run_sim.sh (pid {pid}) started no python check in {timeout} s")


def test_ctrl_c_during_the_parameter_check_exits_130_without_a_traceback(tmp_path, monkeypatch):
    """Ctrl-C while the --set/--config check imports rclpy printed a 20-line KeyboardInterrupt traceback."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "2", "--no-record")
    maps = Path(f"/proc/{_python_child(run.proc.pid, 60)}/maps")
    deadline = time.monotonic() + 60
    while b"_rclpy_pybind11" not in maps.read_bytes():   # inside its imports: past Python's own start-up
        assert time.monotonic() < deadline, "the check never loaded rclpy"
        time.sleep(0.002)
    os.killpg(run.proc.pid, signal.SIGINT)        # what a terminal's Ctrl-C does: the whole foreground group
    rc = run.wait(60)
    assert rc in (130, -signal.SIGINT), run.stdout + run.stderr
    assert "Traceback" not in run.stderr and "KeyboardInterrupt" not in run.stderr, run.stderr
    assert "started" not in run.stdout, run.stdout
    run.assert_nothing_left()
