"""run_sim.sh's failure paths as a user meets them (issue 10): no ROS_DOMAIN_ID set (unless the test is
about setting it), the message read from stderr, the exit code, and no process left behind.

- a failure message reaches stderr (the domain picker once sent it to /dev/null for the whole script)
- one run per domain: a second run on a held ROS_DOMAIN_ID is refused and the first is unharmed;
  a foreign publisher on the run's topics stops the run, which is never reported complete
- a dead recorder stops the run at once and points at scripts/bag.sh repair
- a --set key that no node declares is refused before any node starts, with the nearest valid name
"""
from __future__ import annotations

import json
import re
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from helpers import RosProcess, assert_no_orphans, marked_processes
from test_run_sim import REPO, RUN_SIM, wait_until

pytestmark = pytest.mark.ros
PUBLISHER = REPO / "test" / "bag" / "publisher.py"


class Run:
    """scripts/run_sim.sh started as a user would, with stdout and stderr kept apart."""
    started: list["Run"] = []

    def __init__(self, tmp_path: Path, *args: str, domain: int | None = None, out: str = "run"):
        Run.started.append(self)
        self.marker = uuid.uuid4().hex
        env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
        env["AFFINE_NH_TEST_MARKER"] = self.marker
        if domain is not None:
            env["ROS_DOMAIN_ID"] = str(domain)
        self.out = tmp_path / out
        self.stdout_path, self.stderr_path = tmp_path / f"{out}.stdout", tmp_path / f"{out}.stderr"
        args = args if "--processes" in args else ("--processes", "three", *args)   # one node a process
        self.proc = subprocess.Popen([str(RUN_SIM), "--out", str(self.out), *args], stdout=open(self.stdout_path, "wb"),
                                     stderr=open(self.stderr_path, "wb"), stdin=subprocess.DEVNULL, env=env,
                                     start_new_session=True)

    @property
    def stdout(self) -> str:
        return self.stdout_path.read_text(errors="replace")

    @property
    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def wait(self, timeout: float = 240) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGKILL)

    def wait_for(self, text: str, timeout: float = 120, log: str | None = None) -> None:
        path = self.out / "logs" / log if log else self.stdout_path
        wait_until(lambda: path.is_file() and text in path.read_text(errors="replace"), timeout, text, self.stderr_path)

    def node_pids(self, name: str) -> list[int]:
        return [pid for pid, cmd in marked_processes(self.marker) if f"/{name} " in cmd or cmd.endswith(f"/{name}")]

    def kill_node(self, name: str, sig: int = signal.SIGKILL) -> int:
        """Signal the run's node `name` (SIGKILL: what a crash looks like; SIGSTOP: a hang); its pid."""
        pids = self.node_pids(name)
        assert pids, marked_processes(self.marker)
        for pid in pids:
            os.kill(pid, sig)
        return pids[0]

    def assert_nothing_left(self) -> None:
        assert_no_orphans(self.marker, self.stderr_path)

    def diagnosis(self, *nodes: str, lines: int = 25) -> str:
        """stderr, the tail of stdout and of each node's log: why a realtime run went wrong, readable in CI's output
        (the run directory is gone with the CI machine)."""
        parts = [self.stderr, "--- stdout (tail) ---", *self.stdout.splitlines()[-lines:]]
        for node in nodes:
            log = self.out / "logs" / f"{node}.log"
            text = log.read_text(errors="replace").splitlines()[-lines:] if log.is_file() else ["(no log)"]
            parts += [f"--- {node}.log (tail) ---", *text]
        return "\n".join(parts)


@pytest.fixture(autouse=True)
def _kill_leftovers():
    """Whatever a test asserted first: no node of its runs survives it (the tests assert that too)."""
    yield
    for run in Run.started:
        if run.proc.poll() is None:
            os.killpg(run.proc.pid, signal.SIGKILL)
        for pid, _ in marked_processes(run.marker):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    Run.started.clear()


def _default_environment(monkeypatch):
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)


# ---- item 1: the messages reach stderr ----------------------------------------------------------
def test_failure_messages_reach_stderr_without_ros_domain_id(tmp_path, monkeypatch):
    _default_environment(monkeypatch)
    (tmp_path / "run" / "bag").mkdir(parents=True)         # an existing run
    run = Run(tmp_path, "--duration", "1")
    assert run.wait(60) == 2, run.stdout + run.stderr
    assert f"--out {tmp_path / 'run'} holds a run already (bag); a run never overwrites another's" in run.stderr, \
        run.stderr
    run.assert_nothing_left()
    run = Run(tmp_path, "--duration", "1", "--no-record")     # nor without recording: its logs would go (trial 5)
    assert run.wait(60) == 2, run.stdout + run.stderr
    assert f"--out {tmp_path / 'run'} holds a run already (bag); a run never overwrites another's" in run.stderr, \
        run.stderr
    assert not (tmp_path / "run" / "logs").exists()
    run.assert_nothing_left()

    run = Run(tmp_path, "--mode", "realtime", "--duration", "120", "--no-record", out="killed")
    run.wait_for("running (realtime)", log="plant_node.log")
    plant = run.kill_node("plant_node")
    rc = run.wait(60)
    assert rc == 1, run.stdout + run.stderr
    log = run.out / "logs" / "plant_node.log"
    assert f"plant_node (pid {plant}) exited with status 137 (killed by SIGKILL); last lines of {log}" \
        in run.stderr, run.stderr
    assert "Killed" not in run.stderr.replace("killed by SIGKILL", "")   # no bash job notice besides
    run.assert_nothing_left()


# ---- item 2: one run per domain ------------------------------------------------------------------
def test_second_run_on_a_held_domain_is_refused_and_the_first_is_unharmed(tmp_path, ros_domain):
    """(2.0005 s, not a whole number of periods: the lock-step summary said duration_s 2.0 where simulate.sh says
    the requested 2.0005, issue 10 trial 6, N-26.)"""
    first = Run(tmp_path, "--duration", "2.0005", domain=ros_domain, out="first")
    first.wait_for(f"ROS_DOMAIN_ID={ros_domain}")             # it holds the domain from here on
    second = Run(tmp_path, "--duration", "2", domain=ros_domain, out="second")
    assert second.wait(60) == 2, second.stdout + second.stderr
    assert (f"ROS_DOMAIN_ID={ros_domain} is in use by another run (pid {first.proc.pid}: run_sim.sh --out "
            f"{first.out}" in second.stderr), second.stderr
    assert "unset ROS_DOMAIN_ID" in second.stderr, second.stderr
    assert not (tmp_path / "second").exists()
    second.assert_nothing_left()
    assert first.wait() == 0, first.stdout + first.stderr
    first.assert_nothing_left()
    offline = tmp_path / "offline"
    sim = subprocess.run([str(REPO / "scripts" / "simulate.sh"), "--duration", "2.0005", "--out", str(offline), "--quiet"],
                         capture_output=True, text=True, timeout=300)
    assert sim.returncode == 0, sim.stderr
    a = json.loads((first.out / "summary.json").read_text())
    b = json.loads((offline / "summary.json").read_text())
    assert set(a) == set(b)
    for key, value in b.items():
        if key != "wall_time_s":
            assert a[key] == (pytest.approx(value, abs=1e-9, rel=0) if isinstance(value, (float, list)) else value), key


def test_a_foreign_publisher_stops_the_run(tmp_path, ros_domain):
    """A stray node on the run's domain (which the lock cannot see) fails the run; nothing is reported complete."""
    run = Run(tmp_path, "--duration", "60", domain=ros_domain)
    stray = None
    try:
        run.wait_for("plant: t = 1.000 s")
        stray = RosProcess([sys.executable, str(PUBLISHER), "/affine_nh/state", "state", "10", "100000"],
                           domain_id=ros_domain, log_path=tmp_path / "stray.log", name="stray")
        rc = run.wait(120)
    finally:
        if stray is not None:
            stray.stop()
    assert rc == 1, run.stdout + run.stderr
    assert "trajectory_node (pid" in run.stderr and "exited with status 1" in run.stderr, run.stderr
    assert "foreign publisher on /affine_nh/state" in run.stderr and "is not part of this run" in run.stderr, run.stderr
    first = run.stderr.splitlines()[0]     # the cause in the first line, not 12 lines below (trial 4, N-11)
    assert "exited with status 1: it stopped the run for mixed data, foreign publisher on /affine_nh/state: node /" \
        in first and "is not part of this run" in first, run.stderr
    assert "run complete" not in run.stdout.replace("plant: run complete", ""), run.stdout
    assert not (run.out / "summary.json").exists()
    run.assert_nothing_left()
    _assert_marked_mixed(run, tmp_path, "foreign publisher on /affine_nh/state: node /")


def _assert_marked_mixed(run: Run, tmp_path: Path, reason: str) -> None:
    """The bag left behind says why the run was stopped (bag.sh info), and analyze.sh refuses it (exit 2)."""
    bag = run.out / "bag"
    assert f"the bag {bag} is marked as mixed data" in run.stdout, run.stdout
    info = subprocess.run([str(REPO / "scripts" / "bag.sh"), "info", str(bag)], capture_output=True, text=True,
                          timeout=120)
    assert info.returncode == 0, info.stderr
    assert f"MIXED:        the run was stopped for mixed data ({reason}" in info.stdout, info.stdout
    analysis = tmp_path / "analysis"
    res = subprocess.run([str(REPO / "scripts" / "analyze.sh"), str(bag), "--out", str(analysis)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 2, res.stdout + res.stderr
    assert f"analyze.sh: error: {bag}: the run was stopped for mixed data ({reason}" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr and not (analysis / "summary.json").exists(), res.stderr


def test_a_stray_suite_node_started_by_hand_stops_the_run(tmp_path, ros_domain):
    """issue 10 G: a controller_node started by hand holds no domain lock; a run on its domain is stopped by
    the graph guard (exit 1), which names the node and says what to do; the bag is marked as mixed."""
    stray = RosProcess.ros_run("affine_nh_controller", "controller_node", domain_id=ros_domain,
                               log_path=tmp_path / "stray.log")
    try:
        stray.wait_for_output("unconfigured: waiting for configure", timeout=60)   # a lifecycle node, left so
        run = Run(tmp_path, "--duration", "3", domain=ros_domain)
        rc = run.wait(180)
        assert stray.running, stray.output()         # the run stopped only its own nodes
    finally:
        stray.stop()
    assert rc == 1, run.stdout + run.stderr
    named = "a second node named /affine_nh/controller_node (another run's, one started by hand"
    assert "trajectory_node (pid" in run.stderr and named in run.stderr, run.stderr
    assert "pgrep -af controller_node" in run.stderr and "run on a free domain (unset ROS_DOMAIN_ID)" in run.stderr
    assert "run complete" not in run.stdout and not (run.out / "summary.json").exists(), run.stdout
    run.assert_nothing_left()
    _assert_marked_mixed(run, tmp_path, "foreign ")


# ---- item 3: a dead recorder --------------------------------------------------------------------
def test_a_dead_recorder_stops_the_run(tmp_path, monkeypatch):
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "60")
    run.wait_for("plant: t = 1.000 s")
    recorder = run.kill_node("recorder_node")
    rc = run.wait(60)
    assert rc == 1, run.stdout + run.stderr
    bag = run.out / "bag"
    assert f"recorder_node (pid {recorder}) exited with status 137 (killed by SIGKILL) before the run ended" \
        in run.stderr, run.stderr
    assert f"scripts/bag.sh repair {bag}" in run.stderr, run.stderr
    assert "run complete" not in run.stdout and "plant: t = 50" not in run.stdout, run.stdout   # stopped at once
    run.assert_nothing_left()


def test_a_stalled_recorder_that_lost_messages_fails_the_run(tmp_path, monkeypatch):
    """A recorder stopped (SIGSTOP) for 8 s of simulated time of a lock-step run loses what the publishers'
    5000 samples could not hold; the run then says so and exits 1 ("complete": false)."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "20", "--processes", "one")
    run.wait_for("plant: t = 2.000 s")
    run.kill_node("recorder_node", signal.SIGSTOP)
    run.wait_for("plant: t = 10.000 s")
    run.kill_node("recorder_node", signal.SIGCONT)
    assert run.wait(240) == 1, run.stdout + run.stderr
    # a hole, or (when the stop outlived the DDS lease and the publishers had not found the recorder again
    # before the end) rows that end early: both are the data's incompleteness, named
    assert re.search(r"run_sim\.sh: the recorded data is incomplete \((no rows for t = |data ends at t = )",
                     run.stderr), run.stderr
    assert json.loads((run.out / "summary.json").read_text())["complete"] is False
    run.assert_nothing_left()


def test_a_realtime_recorder_stalled_past_the_publishers_history_names_what_it_lost(tmp_path, monkeypatch):
    """A recorder stopped (SIGSTOP) for 2 s of a realtime run loses what the publishers' last 100 samples
    (0.1 s at 1 kHz) could not hold; the exit-1 line says how many messages it lost and on which topics (it
    pointed at the recorder's log: issue 10 trial 2, item 15)."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--mode", "realtime", "--duration", "8")
    run.wait_for("plant: t = 2.000 s")
    run.kill_node("recorder_node", signal.SIGSTOP)
    run.wait_for("plant: t = 4.000 s")
    run.kill_node("recorder_node", signal.SIGCONT)
    assert run.wait(240) == 1, run.stdout + run.stderr
    info = subprocess.run([str(REPO / "scripts" / "bag.sh"), "info", str(run.out / "bag"), "--json"],
                          capture_output=True, text=True, timeout=120)
    assert info.returncode == 0, info.stderr
    lost = json.loads(info.stdout)["lost_total"]
    assert lost > 0, info.stdout
    assert "run_sim.sh: the recorded data is incomplete (no rows for t = " in run.stderr, run.stderr
    assert f"the recorder lost {lost} messages on /affine_nh/" in run.stderr, run.stderr
    assert "the machine was loaded?" in run.stderr, run.stderr
    assert json.loads((run.out / "summary.json").read_text())["complete"] is False
    run.assert_nothing_left()


def test_a_frozen_controller_ends_a_lockstep_run_after_the_answer_timeout(tmp_path, monkeypatch):
    """SIGSTOP of controller_node in a lock-step run: the plant re-publishes, then after
    lockstep_answer_timeout ends the run (exit 1) naming the unresponsive controller; nothing is left
    (the stopped process too). It waited for ever before (issue 10 trial, item 41)."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "30", "--set", "lockstep_answer_timeout=3")
    run.wait_for("plant: t = 1.000 s")
    run.kill_node("controller_node", signal.SIGSTOP)
    assert run.wait(120) == 1, run.stdout + run.stderr
    assert "plant_node (pid" in run.stderr and "exited with status 1" in run.stderr, run.stderr
    assert "the controller (controller_node) is not responding (stopped, hung, or left inactive" in run.stderr, run.stderr
    assert "run complete" not in run.stdout, run.stdout
    run.assert_nothing_left()


def test_a_controller_deactivated_and_activated_mid_run_is_not_reported_as_one_run(tmp_path, monkeypatch):
    """lifecycle.sh deactivate then activate during a lock-step run: the controller begins again at t = 0 of
    eq. (19), so the run is not one run of the law: exit 1 naming the instant, "complete": false (it was
    reported as a complete paper run: issue 10 trial 2, item 27)."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "8", "--processes", "one")
    run.wait_for("plant: t = 1.000 s")
    domain = run.stdout.split("ROS_DOMAIN_ID=", 1)[1].split(",", 1)[0]
    for command in ("deactivate", "activate"):
        res = subprocess.run([str(REPO / "scripts" / "lifecycle.sh"), "--domain", domain, "controller_node", command],
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stdout + res.stderr
    assert run.wait(240) == 1, run.stdout + run.stderr
    assert "the controller began again (re-activated or ~/reset) at t = " in run.stderr, run.stderr
    summary = json.loads((run.out / "summary.json").read_text())
    assert summary["complete"] is False and len(summary["controller_restarts_s"]) == 1, summary
    run.assert_nothing_left()


def _lifecycle(run: "Run", command: str, node: str = "controller_node") -> None:
    domain = run.stdout.split("ROS_DOMAIN_ID=", 1)[1].split(",", 1)[0]
    res = subprocess.run([str(REPO / "scripts" / "lifecycle.sh"), "--domain", domain, node, command],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.mark.parametrize("args", [("--processes", "one"), ("--processes", "three"),
                                  ("--mode", "realtime", "--processes", "three")])
def test_a_controller_shut_down_mid_run_ends_the_run_at_once_naming_it(tmp_path, monkeypatch, args):
    """lifecycle.sh controller_node shutdown (-> finalized) during a run: the controller ends its process
    (status 1) and the run stops naming the cause. It waited for the 30 s lock-step answer timeout ("not
    responding") or ~85 s in realtime ("exited with status 0") before (issue 10 trial 2, items 16, 17)."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "60", *args)
    run.wait_for("plant: t = 1.000 s")
    _lifecycle(run, "shutdown")
    assert run.wait(120) == 1, run.stdout + run.stderr
    assert "run_sim.sh: controller_node was shut down through its lifecycle (finalized) during the run" \
        in run.stderr, run.stderr
    assert "not responding" not in run.stderr and "lockstep_answer_timeout" not in run.stderr, run.stderr
    assert "run complete" not in run.stdout, run.stdout
    run.assert_nothing_left()


def test_a_controller_deactivated_in_a_lockstep_run_is_named_at_once(tmp_path, monkeypatch):
    """lifecycle.sh deactivate in a lock-step run: the plant says at once that the controller is inactive and
    that it waits for activate up to lockstep_answer_timeout; at the timeout the cause is "left inactive",
    not "not responding" (issue 10 trial 2, items 5 and 16)."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "60", "--processes", "one", "--set", "lockstep_answer_timeout=3")
    run.wait_for("plant: t = 1.000 s")
    _lifecycle(run, "deactivate")
    assert run.wait(120) == 1, run.stdout + run.stderr
    assert "plant: controller_node is inactive (deactivated during the run at t = " in run.stdout, run.stdout
    assert "waiting for activate up to lockstep_answer_timeout (3 s)" in run.stdout, run.stdout
    assert "the controller (controller_node) was left inactive (deactivated at t = " in run.stderr, run.stderr
    assert "not responding" not in run.stderr, run.stderr
    run.assert_nothing_left()


def test_a_realtime_deactivation_is_named_as_the_cause_of_the_gap(tmp_path, monkeypatch):
    """deactivate, then activate, in a realtime run: the rows' gap is the controller's inactive span, and the
    message says so instead of pointing at the recorder (issue 10 trial 2, item 14)."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "40", "--mode", "realtime")   # lifecycle.sh took up to 10 s under load
    run.wait_for("plant: t = 1.000 s")
    _lifecycle(run, "deactivate")
    _lifecycle(run, "activate")
    why = lambda: run.diagnosis(*_REALTIME_LOGS)   # noqa: E731 - the message of each assertion below
    assert run.wait(120) == 1, why()
    assert "the recorded data is incomplete (controller_node was inactive (deactivated during the run) from t = " \
        in run.stderr, why()
    assert "controller_node.log" in run.stderr and "recorder_node.log" not in run.stderr, why()
    summary = json.loads((run.out / "summary.json").read_text())
    assert summary["complete"] is False and len(summary["controller_inactive_s"]) == 1, f"{summary}\n{why()}"
    # the inactive span is a gap caused by it (under load the start may leave one more, without a cause)
    assert any(g.get("cause") == "controller_node was inactive" for g in summary["gaps"]
               if g["topic"].endswith("controller_status")), f"{summary}\n{why()}"
    run.assert_nothing_left()


#: the logs that explain a realtime run's missing data (a CI failure's only record of them)
_REALTIME_LOGS = ("trajectory_node", "recorder_node", "controller_node", "plant_node")


def test_a_realtime_run_starts_once_trajectory_node_can_receive_the_state(tmp_path, monkeypatch):
    """trajectory_node's reference starts at the first state it receives. The plant started (t = 0) once the
    controller and the recorder had matched its state, and trajectory_node's subscription matched 0.4 to 1.3 s
    later on a loaded machine: no reference for that long (twice in fresh-clone CI for a whole run). Here
    trajectory_node is stopped (SIGSTOP) as the plant's process starts and held for 3 s after the plant is built
    (before, the plant ran without it then, and the reference began 3 s after the plant's t = 0): the reference's
    t = 0 must be the plant's."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "4", "--mode", "realtime")
    # (not before: a participant stopped while the lifecycle client discovers the controller left it unanswered)
    run.wait_for("started plant_node")   # the controller is configured; the plant's process has only begun
    pid = run.kill_node("trajectory_node", signal.SIGSTOP)
    try:
        run.wait_for("waiting for controller_node", log="plant_node.log")
        time.sleep(3.0)   # the length of the stop: the controller and the recorder match the plant meanwhile
    finally:
        try:
            os.kill(pid, signal.SIGCONT)
        except ProcessLookupError:   # the run ended (the assertions below say how)
            pass
    why = lambda: run.diagnosis(*_REALTIME_LOGS)   # noqa: E731
    assert run.wait(120) in (0, 1), why()
    # the reference's t = 0 is the plant's (the state trajectory_node took first is the plant's first), and
    # the data names no missing reference (a loaded machine may still lose messages in the recorder: exit 1)
    logs = run.out / "logs"
    plant_zero = re.search(r"t = 0 at stamp (\d+) ns", (logs / "plant_node.log").read_text())
    reference_zero = re.search(r"first state received \(stamp (\d+) ns", (logs / "trajectory_node.log").read_text())
    assert plant_zero and reference_zero and plant_zero.group(1) == reference_zero.group(1), why()
    assert "no reference for" not in run.stderr, why()
    run.assert_nothing_left()


def test_the_escalation_names_the_node_still_running(tmp_path, monkeypatch):
    """A node that does not stop on SIGINT (here: stopped with SIGSTOP) is named in the escalation line."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "3", "--mode", "realtime", "--no-record")
    run.wait_for("plant: t = 1.000 s")
    pid = run.kill_node("trajectory_node", signal.SIGSTOP)
    run.wait(120)
    assert f"nodes still running after SIGINT: trajectory_node (pid {pid}); escalating" in run.stdout, run.stdout
    run.assert_nothing_left()


# ---- the kill trial: run_sim.sh itself hung up on or killed ------------------------------------------
@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGKILL])
def test_nodes_stop_when_run_sim_is_hung_up_on_or_killed(tmp_path, monkeypatch, sig):
    """SIGHUP (a closed terminal) stops the run (exit 129); SIGKILL cannot be trapped, so each node gets SIGTERM
    when the script dies (PR_SET_PDEATHSIG): nothing is left, the bag is finalised and the domain is free."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--mode", "realtime", "--duration", "60")
    run.wait_for("plant: t = 1.000 s")
    domain = run.stdout.split("ROS_DOMAIN_ID=", 1)[1].split(",", 1)[0]
    os.kill(run.proc.pid, sig)
    rc = run.proc.wait(timeout=120)
    assert rc == (129 if sig == signal.SIGHUP else -signal.SIGKILL), run.stdout + run.stderr
    if sig == signal.SIGHUP:   # said on stdout only, so a log of stderr showed nothing (issue 10 trial 5, N-18)
        assert (f"run_sim.sh: interrupted (SIGHUP): the nodes were stopped; the bag of the run "
                f"so far: {run.out / 'bag'}") in run.stderr, run.stderr
    wait_until(lambda: not marked_processes(run.marker), 60, "the nodes to stop", run.stdout_path)
    run.assert_nothing_left()
    recorder_log = (run.out / "logs" / "recorder_node.log").read_text()
    assert "bag finalised" in recorder_log, recorder_log
    info = subprocess.run([str(REPO / "scripts" / "bag.sh"), "info", str(run.out / "bag")], capture_output=True,
                          text=True, timeout=120)
    assert info.returncode == 0, info.stderr
    if sig == signal.SIGKILL:   # the lock went with the nodes: a run on that domain starts
        monkeypatch.setenv("ROS_DOMAIN_ID", domain)
        after = Run(tmp_path, "--duration", "1", "--no-record", domain=int(domain), out="after")
        assert after.wait(180) == 0, after.stdout + after.stderr
        after.assert_nothing_left()


# ---- item 5: --set keys no node declares ----------------------------------------------------------
@pytest.mark.parametrize("setting, named", [
    ("ks=2", "has a parameter 'ks'; did you mean controller.ks?"),
    ("state_timeot=0.1", "has a parameter 'state_timeot'; did you mean state_timeout"),
    ("controller.trigger=foo", "controller.trigger is not a configuration key; trigger is a parameter of "
                               "controller_node: --set trigger=VALUE"),
])
def test_a_set_key_no_node_declares_is_refused_with_the_nearest_name(tmp_path, monkeypatch, setting, named):
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--set", setting)
    assert run.wait(120) == 2, run.stdout + run.stderr
    assert f"run_sim.sh: --set {setting}: " in run.stderr and named in run.stderr, run.stderr
    assert "started" not in run.stdout, run.stdout
    assert not run.out.exists()
    run.assert_nothing_left()


def test_node_parameters_list_matches_what_the_nodes_declare(ros_domain):
    """NODE_PARAMETERS (what --set is checked against) lists exactly the undotted parameters each node declares."""
    import rclpy
    from affine_nh_controller.controller_node import ControllerNode
    from affine_nh_ros.parameters import NODE_PARAMETERS
    from affine_nh_controller.trajectory_node import TrajectoryNode
    from affine_nh_sim.plant_node import PlantNode

    rclpy.init()
    try:
        plain = rclpy.create_node("plain")
        builtin = set(plain._parameters)         # use_sim_time, ...: rclpy's own
        plain.destroy_node()
        for node_class in (PlantNode, ControllerNode, TrajectoryNode):
            node = node_class()
            try:
                declared = {n for n in node._parameters if "." not in n and n not in builtin}
                listed = {n for n, nodes in NODE_PARAMETERS.items() if node.get_name() in nodes}
                assert declared == listed, (node.get_name(), declared ^ listed)
            finally:
                node.destroy_node()
    finally:
        rclpy.shutdown()


# ---- found trying it: a closed stdout (run_sim.sh | head) -----------------------------------------
def test_a_closed_stdout_stops_every_node(tmp_path, monkeypatch):
    """SIGPIPE once ended the script alone and left every node running. The progress lines come from sed,
    so the script itself meets the closed pipe at its next own line (here: at the end of the run)."""
    _default_environment(monkeypatch)
    marker = uuid.uuid4().hex
    proc = subprocess.Popen([str(RUN_SIM), "--out", str(tmp_path / "run"), "--processes", "three", "--duration", "2"],
                            stdout=subprocess.PIPE, stderr=open(tmp_path / "stderr", "wb"), stdin=subprocess.DEVNULL,
                            env=dict(os.environ, AFFINE_NH_TEST_MARKER=marker), start_new_session=True)
    try:
        for line in proc.stdout:                      # like `head`: read a little, then go away
            if b"started plant_node" in line:
                break
        proc.stdout.close()
        rc = proc.wait(180)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    try:
        assert rc == 141, (tmp_path / "stderr").read_text()
        assert_no_orphans(marker, tmp_path / "stderr")
        assert "bag finalised" in (tmp_path / "run" / "logs" / "recorder_node.log").read_text()
    finally:
        for pid, _ in marked_processes(marker):       # whatever failed first, no node outlives the test
            os.kill(pid, signal.SIGKILL)


def _run_sim_signalled(tmp_path, monkeypatch, wait_for: bytes, signals: list) -> tuple[int, str]:
    """Start run_sim.sh in its own process group, send `signals` (signal, delay) to the group once a stdout
    line holds `wait_for`; return (exit code, stdout), with no node left (asserted)."""
    _default_environment(monkeypatch)
    marker = uuid.uuid4().hex
    proc = subprocess.Popen([str(RUN_SIM), "--out", str(tmp_path / "run"), "--processes", "three", "--duration", "8"],
                            stdout=subprocess.PIPE, stderr=open(tmp_path / "stderr", "wb"), stdin=subprocess.DEVNULL,
                            env=dict(os.environ, AFFINE_NH_TEST_MARKER=marker), start_new_session=True)
    out = []
    try:
        for line in proc.stdout:
            out.append(line.decode(errors="replace"))
            if wait_for in line:
                break
        for sig, delay in signals:
            os.killpg(proc.pid, sig)
            time.sleep(delay)
        out.append(proc.stdout.read().decode(errors="replace"))
        rc = proc.wait(120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    try:
        assert_no_orphans(marker, tmp_path / "stderr")
    finally:
        for pid, _ in marked_processes(marker):
            os.kill(pid, signal.SIGKILL)
    return rc, "".join(out)


def test_sigterm_to_the_group_mid_run_stops_every_node(tmp_path, monkeypatch):
    """SIGTERM to run_sim.sh's process group mid-run (what `timeout` and service managers send) once hung: the
    trap's `wait` on the progress ticker blocked on every child, and the nodes were never signalled."""
    rc, out = _run_sim_signalled(tmp_path, monkeypatch, b"t = 1.000", [(signal.SIGTERM, 0)])
    assert rc == 143, out + (tmp_path / "stderr").read_text()
    assert "stopped; logs in" in out
    assert "bag finalised" in (tmp_path / "run" / "logs" / "recorder_node.log").read_text()


def test_a_second_ctrl_c_while_stopping_leaves_no_node(tmp_path, monkeypatch):
    """Two Ctrl-C 0.3 s apart at start-up once ended the script in the middle of stopping, leaving nodes running."""
    rc, out = _run_sim_signalled(tmp_path, monkeypatch, b"started trajectory_node",
                                 [(signal.SIGINT, 0.3), (signal.SIGINT, 0)])
    assert rc == 130, out + (tmp_path / "stderr").read_text()
    assert "already stopping the nodes" in out and "stopped; logs in" in out


@pytest.mark.skipif(os.geteuid() != 0, reason='mounts a tmpfs (root)')
def test_a_full_disk_fails_the_run_naming_the_recorder_and_the_cause(tmp_path, monkeypatch):
    """--out on a 200 KiB file system (issue 10 trial, item 24): exit 1, the first line names the recorder and
    'No space left on device' (before, only 'exited with status 1'; the cause was 4 lines down), repair named."""
    _default_environment(monkeypatch)
    disk = tmp_path / "disk"
    disk.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(disk)], check=True)
    try:
        run = Run(tmp_path, "--duration", "3", "--out", str(disk / "run"))   # the last --out counts; logs stay off the disk
        rc = run.wait(180)
        first = run.stderr.splitlines()[0] if run.stderr else ""
        assert rc == 1, run.stdout + run.stderr
        assert first.startswith("run_sim.sh: recorder_node (pid ") and \
            "exited with status 1 (writing the bag: No space left on device) before the run ended" in first, run.stderr
        assert f"scripts/bag.sh repair {disk / 'run' / 'bag'}" in first, run.stderr
        assert "Traceback" not in run.stderr and "run complete" not in run.stdout, run.stdout + run.stderr
        run.assert_nothing_left()
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


# ---- trial 3: a failure names the node that sent nothing -------------------------------------------
def test_a_realtime_run_without_any_reference_fails_naming_trajectory_node(tmp_path, monkeypatch):
    """trajectory_node stopped before it sent its first reference (the plant then starts the run): the bag holds no
    reference and no control_input. It exited 0 "run complete" with all-null results (issue 10 trial 3, item 24)."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--mode", "realtime", "--duration", "3")
    run.wait_for("started plant_node")
    run.kill_node("trajectory_node", signal.SIGSTOP)   # (it publishes from the plant's first state on)
    assert run.wait(240) == 1, run.stdout + run.stderr
    assert "run_sim.sh: the recorded data is incomplete (no reference for t = 0.000 to " in run.stderr, run.stderr
    assert "trajectory_node published none (see its log)" in run.stderr, run.stderr
    assert f"see {run.out / 'logs' / 'trajectory_node.log'}" in run.stderr, run.stderr
    assert "[run_sim] run complete" not in run.stdout, run.stdout
    summary = json.loads((run.out / "summary.json").read_text())
    assert summary["complete"] is False and summary["gaps"][0]["node"] == "trajectory_node", summary
    run.assert_nothing_left()


@pytest.mark.parametrize("node, missing", [("trajectory_node", "no reference"), ("plant_node", "no state")])
def test_a_node_stalled_mid_run_is_named_not_the_recording(tmp_path, monkeypatch, node, missing):
    """SIGSTOP of trajectory_node (or plant_node) for 2 s of a realtime run: exit 1 naming what stopped and who
    publishes it, the span once; it blamed the recording ("see recorder_node.log"), listed the gap once per topic,
    and printed "[run_sim] run complete" before the failure (issue 10 trial 3, items 25, 46)."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--mode", "realtime", "--duration", "6")
    run.wait_for("plant: t = 2.000 s")
    run.kill_node(node, signal.SIGSTOP)
    time.sleep(2)
    run.kill_node(node, signal.SIGCONT)
    assert run.wait(240) == 1, run.stdout + run.stderr
    line = next(x for x in run.stderr.splitlines() if x.startswith("run_sim.sh: the recorded data is incomplete"))
    assert f"{missing} for t = " in line and f"{node} published none (see its log)" in line, line
    assert f"see {run.out / 'logs' / node}.log" in line and "recorder_node.log" not in line, line
    assert "[run_sim] run complete" not in run.stdout, run.stdout
    run.assert_nothing_left()


def test_a_stopped_trajectory_in_lockstep_is_named_not_the_controller(tmp_path, monkeypatch):
    """SIGSTOP of trajectory_node in a lock-step run: the controller waits for the reference, and the plant's answer
    timeout named the controller "not responding" (issue 10 trial 3, item 33)."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "30", "--set", "lockstep_answer_timeout=3")
    run.wait_for("plant: t = 1.000 s")
    run.kill_node("trajectory_node", signal.SIGSTOP)
    assert run.wait(120) == 1, run.stdout + run.stderr
    first = run.stderr.splitlines()[0]
    assert first.startswith("run_sim.sh: plant_node (pid ") and "no reference from trajectory_node for t = " in first, \
        run.stderr
    assert "trajectory_node.log" in first and "not responding" not in run.stderr, run.stderr
    run.assert_nothing_left()


# ---- trial4: the final analysis killed or interrupted (the bag is complete by then) ----------------
def _analysis_pid(run: Run) -> int:
    """The pid of the run's final analysis (python -m affine_nh_bag.cli analyze), once it runs."""
    found: list[int] = []
    wait_until(lambda: found.extend(pid for pid, cmd in marked_processes(run.marker) if "affine_nh_bag.cli analyze" in cmd)
               or found, 120, "the final analysis", run.stderr_path)
    return found[0]


def test_a_killed_final_analysis_says_how_it_ended_and_that_the_bag_is_complete(tmp_path, monkeypatch):
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "2")
    os.kill(_analysis_pid(run), signal.SIGKILL)
    assert run.wait(120) == 1, run.stdout + run.stderr
    bag = run.out / "bag"
    assert "ended with status 137 (killed by SIGKILL)" in run.stderr, run.stderr
    assert f"the bag {bag} is complete" in run.stderr, run.stderr
    assert f"scripts/analyze.sh {bag} --out {run.out}" in run.stderr, run.stderr
    assert "Traceback" not in run.stderr and "Killed" not in run.stderr.replace("killed by SIGKILL", "")
    run.assert_nothing_left()


def test_sigterm_during_the_final_analysis_stops_it_and_says_the_bag_is_complete(tmp_path, monkeypatch):
    """The analysis held stopped (SIGSTOP) makes 'interrupted while it ran' certain: the trap must act at once,
    stop the analysis and say on stderr that the bag is complete and the figures are not."""
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "2")
    os.kill(_analysis_pid(run), signal.SIGSTOP)
    os.kill(run.proc.pid, signal.SIGTERM)
    assert run.wait(120) == 143, run.stdout + run.stderr
    bag = run.out / "bag"
    assert f"interrupted (SIGTERM) during the analysis: the bag {bag} is complete" in run.stderr, run.stderr
    assert f"the analysis was stopped: scripts/analyze.sh {bag} --out {run.out} makes them" in run.stderr, run.stderr
    assert "bag of the run so far" not in run.stdout, run.stdout
    run.assert_nothing_left()


def test_a_bag_directory_removed_mid_run_is_said_to_be_gone_not_to_be_repaired(tmp_path, monkeypatch):
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "5")
    bag = run.out / "bag"
    wait_until(lambda: (bag / "bag_0.mcap").is_file(), 120, "the recording", run.stderr_path)
    subprocess.run(["rm", "-rf", str(bag)], check=True)
    assert run.wait(120) == 1, run.stdout + run.stderr
    assert f"the bag directory {bag} was removed during the run; nothing of the recording is left" in run.stderr, \
        run.stderr
    assert "bag.sh repair" not in run.stderr, run.stderr
    run.assert_nothing_left()


def test_stdout_on_a_full_disk_stops_the_run_with_one_line_on_stderr(tmp_path, monkeypatch):
    """`run_sim.sh > run.log` on a full disk: the first progress line that cannot be written stops the run
    (its output is lost, as with `cat > /dev/full`), saying so once, not an exit 1 with nothing anywhere."""
    _default_environment(monkeypatch)
    marker = uuid.uuid4().hex
    with open("/dev/full", "wb") as full, open(tmp_path / "stderr", "wb") as err:
        proc = subprocess.Popen([str(RUN_SIM), "--out", str(tmp_path / "run"), "--duration", "2"], stdout=full,
                                stderr=err, stdin=subprocess.DEVNULL, start_new_session=True,
                                env=dict(os.environ, AFFINE_NH_TEST_MARKER=marker))
    try:
        rc = proc.wait(180)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    stderr = (tmp_path / "stderr").read_text()
    try:
        assert rc == 1, stderr
        assert stderr.splitlines() == ["run_sim.sh: cannot write to stdout: No space left on device; stopping"], stderr
        assert_no_orphans(marker, tmp_path / "stderr")
    finally:
        for pid, _ in marked_processes(marker):
            os.kill(pid, signal.SIGKILL)
