"""scripts/run_sim.sh: completes a run, stops every node it started on SIGINT, and names a node that dies;
where a `ros2` command exists it starts the nodes with `ros2 run`.

Every process run_sim.sh starts inherits a marker in its environment; after the script has
exited, no process carrying the marker may be left.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
import uuid
from pathlib import Path

import pytest
from helpers import assert_no_orphans, marked_processes  # noqa: F401  (used here and by the other run_sim tests)

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]
RUN_SIM = REPO / "scripts" / "run_sim.sh"


def start_run_sim(tmp_path: Path, ros_domain: int, *args: str) -> tuple[subprocess.Popen, str, Path]:
    marker = uuid.uuid4().hex
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain), AFFINE_NH_TEST_MARKER=marker)
    log = tmp_path / "run_sim.out"
    args = args if "--processes" in args else ("--processes", "three", *args)   # these tests: one node a process
    proc = subprocess.Popen([str(RUN_SIM), "--out", str(tmp_path / "run"), *args], stdout=open(log, "wb"),
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env, start_new_session=True)
    return proc, marker, log


def run_sim_as_user(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    """run_sim.sh --out tmp_path/run ARGS to its end in the user's environment (no ROS_DOMAIN_ID); fails
    the test if it leaves a process behind."""
    marker = uuid.uuid4().hex
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["AFFINE_NH_TEST_MARKER"] = marker
    (tmp_path / "none").touch()      # assert_no_orphans shows this "log" if anything is left
    try:  # whatever it started is killed by assert_no_orphans
        return subprocess.run([str(RUN_SIM), "--out", str(tmp_path / "run"), *args], capture_output=True,
                              text=True, timeout=120, env=env, stdin=subprocess.DEVNULL)
    finally:
        assert_no_orphans(marker, tmp_path / "none")


def wait_run_sim(proc: subprocess.Popen, log: Path, timeout: float = 240) -> tuple[int, str]:
    """Wait for run_sim.sh to exit (killing its process group if it does not); (exit code, its output)."""
    try:
        rc = proc.wait(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    return rc, log.read_text(errors="replace")


def wait_until(condition, timeout: float, what: str, log: Path) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}:\n{log.read_text(errors='replace')}")
        time.sleep(0.1)


def test_run_sim_completes_and_leaves_nothing_behind(tmp_path, ros_domain):
    proc, marker, log = start_run_sim(tmp_path, ros_domain, "--duration", "1.5")
    rc, out = wait_run_sim(proc, log)
    assert rc == 0, out
    assert "run complete" in out
    assert "plant: run complete: 1.500 s simulated" in out
    for node in ("plant_node", "controller_node", "trajectory_node"):
        assert (tmp_path / "run" / "logs" / f"{node}.log").is_file()
    assert_no_orphans(marker, log)


# ros2cli is not published on PyPI, so this machine has no `ros2` command. This shim stands in for
# it: `ros2 run PKG EXE ARGS...` resolved as ros2 run does (ament index prefix + lib/PKG/EXE), and
# each call logged, so the test sees which command run_sim.sh used.
ROS2_SHIM = """#!/usr/bin/env bash
echo "ros2 $*" >> "$AFFINE_NH_ROS2_SHIM_LOG"
[ "$1" = run ] || { echo "ros2 shim: only 'ros2 run' is implemented" >&2; exit 2; }
pkg="$2"; exe="$3"; shift 3
prefix="$(python -c 'import sys; from ament_index_python.packages import get_package_prefix; print(get_package_prefix(sys.argv[1]))' "$pkg")" || exit 1
exec "$prefix/lib/$pkg/$exe" "$@"
"""


def test_run_sim_uses_ros2_run_where_the_command_exists(tmp_path, ros_domain, monkeypatch):
    shim_dir = tmp_path / "bin"
    shim_dir.mkdir()
    (shim_dir / "ros2").write_text(ROS2_SHIM)
    (shim_dir / "ros2").chmod(0o755)
    shim_log = tmp_path / "ros2_calls.log"
    monkeypatch.setenv("PATH", f"{shim_dir}:{os.environ['PATH']}")
    monkeypatch.setenv("AFFINE_NH_ROS2_SHIM_LOG", str(shim_log))
    proc, marker, log = start_run_sim(tmp_path, ros_domain, "--duration", "1.0")
    rc, out = wait_run_sim(proc, log)
    assert rc == 0, out
    assert "plant: run complete: 1.000 s simulated" in out
    calls = shim_log.read_text().splitlines()
    for package, executable in (("affine_nh_sim", "plant_node"), ("affine_nh_controller", "controller_node"),
                                ("affine_nh_controller", "trajectory_node")):
        assert any(c.startswith(f"ros2 run {package} {executable} --ros-args") for c in calls), calls
        assert f"ros2 run {package} {executable}" in out, out
    assert_no_orphans(marker, log)


def test_run_sim_sigint_stops_every_node(tmp_path, ros_domain):
    proc, marker, log = start_run_sim(tmp_path, ros_domain, "--mode", "realtime", "--duration", "120",
                                      "--no-record")
    try:
        wait_until(lambda: "started plant_node" in log.read_text(errors="replace")
                   and len(marked_processes(marker)) >= 4, 60, "the three nodes", log)
        plant_log = tmp_path / "run" / "logs" / "plant_node.log"
        wait_until(lambda: plant_log.is_file() and "running (realtime)" in plant_log.read_text(errors="replace"),
                   60, "the plant to run", log)
        assert len(marked_processes(marker)) >= 4     # run_sim.sh + plant, controller, trajectory
        os.kill(proc.pid, signal.SIGINT)              # what Ctrl-C sends
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert rc == 130, log.read_text(errors="replace")
    assert "interrupted (SIGINT)" in log.read_text(errors="replace")
    assert_no_orphans(marker, log)


def test_run_sim_names_a_node_that_dies_and_stops_the_others(tmp_path, ros_domain):
    proc, marker, log = start_run_sim(tmp_path, ros_domain, "--mode", "realtime", "--duration", "120",
                                      "--no-record")
    try:
        plant_log = tmp_path / "run" / "logs" / "plant_node.log"
        wait_until(lambda: plant_log.is_file() and "running (realtime)" in plant_log.read_text(errors="replace"),
                   60, "the plant to run", log)
        controllers = [pid for pid, cmd in marked_processes(marker) if "controller_node" in cmd]
        assert controllers, marked_processes(marker)
        for pid in controllers:
            os.kill(pid, signal.SIGKILL)
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    out = log.read_text(errors="replace")
    assert rc == 1, out
    assert "controller_node (pid" in out and "exited with status" in out
    assert_no_orphans(marker, log)
