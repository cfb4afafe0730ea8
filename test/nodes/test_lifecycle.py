"""controller_node as a managed node over real DDS, and scripts/lifecycle.sh as a user meets it (issue 12).

- unconfigured and inactive: no ControlInput, no ControllerStatus, with the plant and trajectory running
- activate: tracking (||e1|| falls), from t = 0 of eq. (19) (sequence 0, theta_hat = theta_hat0)
- deactivate during a realtime run: one tau = 0 last, nothing after it (the plant holds no stale tau);
  activated again: integrators reset, tracking again
- the state machine refuses activate from unconfigured and deactivate from inactive; the node lives on;
  shutdown (finalized) ends its process with status 1
- lifecycle.sh: unknown node or command -> exit 2 with usage; a node not on the graph -> exit 1 naming
  node, namespace and domain; used against a running run_sim.sh with the domain it printed
(The bridge's lifecycle against the MAVLink emulator: test/mavlink/test_bridge_lifecycle.py; a restarted
controller that commands only once activated: test/network/test_faults.py.)
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import time
import uuid

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("affine_nh_msgs.msg")

from affine_nh_msgs.msg import ControlInput, ControllerStatus  # noqa: E402
from helpers import assert_no_orphans, lifecycle_process  # noqa: E402
from nodes_probe import NS, Probe  # noqa: E402
from test_run_sim import REPO, RUN_SIM  # noqa: E402

pytestmark = pytest.mark.ros

CONTROL = f"{NS}/control_input"
STATUS = f"{NS}/controller_status"
TARGET = f"{NS}/controller_node"
LIFECYCLE_SH = REPO / "scripts" / "lifecycle.sh"
THETA_HAT0 = 1.0      # config/paper.yaml


def user_env(**extra: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env.update(extra)
    return env


def lifecycle_sh(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(LIFECYCLE_SH), *args], capture_output=True, text=True, timeout=timeout,
                          env=user_env())


def transition(ros_domain: int, *commands: str) -> str:
    proc = lifecycle_process(TARGET, *commands, domain_id=ros_domain)
    assert proc.wait(60) == 0, proc.describe()
    return proc.output()


def nonzero(msgs) -> list:
    return [m for m in msgs if np.any(np.asarray(m.tau) != 0.0)]


def test_controller_commands_only_while_active_and_leaves_no_stale_tau(ros_process, ros_domain):
    args = ["--ros-args", "-p", "mode:=realtime", "-p", "run.duration:=60"]
    with Probe() as probe:
        probe.record(CONTROL, ControlInput)
        probe.record(STATUS, ControllerStatus)
        controller = ros_process("affine_nh_controller", "controller_node", *args, activate=False)
        ros_process("affine_nh_controller", "trajectory_node", *args)
        plant = ros_process("affine_nh_sim", "plant_node", *args)
        controller.wait_for_output("unconfigured: waiting for configure", 60)
        time.sleep(1.0)
        assert probe.count(CONTROL) == 0 and probe.count(STATUS) == 0, "an unconfigured controller published"

        assert "controller_node: configure -> inactive" in transition(ros_domain, "configure")
        plant.wait_for_output(r"controller found: running", 60)   # the plant's time runs, the states flow
        time.sleep(1.5)
        assert probe.count(CONTROL) == 0 and probe.count(STATUS) == 0, "an inactive controller published"

        # activate: tracking from t = 0 of eq. (19)
        assert "controller_node: activate -> active" in transition(ros_domain, "activate")
        probe.wait_for(lambda: len(nonzero(probe.messages(CONTROL))) > 100, 20, "commands once active")
        time.sleep(3.0)
        ok = [m for m in probe.messages(STATUS) if m.status == ControllerStatus.STATUS_OK]
        assert ok[0].sequence == 0 and ok[0].theta_hat == THETA_HAT0
        e1 = [float(np.linalg.norm(m.e1)) for m in ok]
        assert e1[-1] < 0.5 * e1[0], f"no tracking once active: ||e1|| {e1[0]:.3f} -> {e1[-1]:.3f}"

        # deactivate during the run: the last command is tau = 0, and nothing follows it
        assert "controller_node: deactivate -> inactive" in transition(ros_domain, "deactivate")
        time.sleep(0.3)
        after_deactivate = time.monotonic()
        time.sleep(1.5)
        assert probe.messages(CONTROL, after_deactivate) == [], "a command after deactivate"
        controls = probe.messages(CONTROL)
        assert np.all(np.asarray(controls[-1].tau) == 0.0), \
            f"the last command is tau = {list(controls[-1].tau)}: the plant would hold a stale tau"
        assert np.any(np.asarray(controls[-2].tau) != 0.0)   # it followed commanding, not a stale period
        last_status = probe.messages(STATUS)[-1]
        assert last_status.detail.startswith("deactivated: tau = 0")
        assert "deactivated: tau = 0 sent, no command until activated" in controller.output()

        # activated again: integrators reset (t = 0 of eq. (19)), tracking again
        resumed = time.monotonic()
        assert "controller_node: activate -> active" in transition(ros_domain, "activate")
        probe.wait_for(lambda: len(nonzero(probe.messages(CONTROL, resumed))) > 50, 20, "commands again")
        first = next(m for m in probe.messages(STATUS, resumed) if m.status == ControllerStatus.STATUS_OK)
        assert first.sequence == 0 and first.theta_hat == THETA_HAT0
        assert all(np.all(np.isfinite(m.tau)) for m in probe.messages(CONTROL))


def test_state_machine_refuses_forbidden_transitions(ros_process, ros_domain):
    controller = ros_process("affine_nh_controller", "controller_node", "--ros-args", "-p", "mode:=lockstep",
                             activate=False)
    controller.wait_for_output("unconfigured: waiting for configure", 60)
    domain = str(ros_domain)
    got = lifecycle_sh("--domain", domain, "controller_node", "activate")
    assert got.returncode == 1, got
    assert ("lifecycle.sh: node /affine_nh/controller_node: transition 'activate' refused in state 'unconfigured' "
            "(allowed: configure, shutdown)") in got.stderr
    assert "Traceback" not in got.stderr and got.stdout == ""

    got = lifecycle_sh("--domain", domain, "controller_node", "configure")
    assert got.returncode == 0 and got.stdout == "controller_node: configure -> inactive\n", got
    got = lifecycle_sh("--domain", domain, "controller_node", "deactivate")
    assert got.returncode == 1, got
    assert re.search(r"transition 'deactivate' refused in state 'inactive' \(allowed: [a-z, ]+\)", got.stderr), got
    allowed = re.search(r"\(allowed: ([a-z, ]+)\)", got.stderr).group(1).split(", ")
    assert sorted(allowed) == ["activate", "cleanup", "shutdown"]

    got = lifecycle_sh("--domain", domain, "controller_node", "get")
    assert got.returncode == 0 and got.stdout.startswith("controller_node: state inactive (allowed: "), got
    got = lifecycle_sh("--domain", domain, "controller_node", "cleanup")
    assert got.returncode == 0 and got.stdout == "controller_node: cleanup -> unconfigured\n", got
    got = lifecycle_sh("--domain", domain, "controller_node", "shutdown")
    assert got.returncode == 0 and got.stdout == "controller_node: shutdown -> finalized\n", got
    # refusals leave the process; shutdown (finalized: it can never act again) ends it with status 1, saying so
    assert controller.wait(30) == 1, controller.describe()
    assert ("shut down through its lifecycle (finalized): it can never act again; ending the process with status 1"
            in controller.output())


@pytest.mark.parametrize("args, message", [
    (["controller_node", "jump"], "unknown command 'jump'"),
    (["plant_node", "get"], "unknown node 'plant_node' (managed nodes: controller_node, vehicle_bridge)"),
    (["controller_node"], "expected NODE and COMMAND, got 1 argument(s)"),
    (["--domain", "x", "controller_node", "get"], "--domain must be a number in 0-232, got 'x'"),
])
def test_lifecycle_sh_bad_usage_exits_2_with_usage(args, message):
    got = lifecycle_sh(*args)
    assert got.returncode == 2, got
    assert message in got.stderr and "usage: scripts/lifecycle.sh" in got.stderr
    assert "Traceback" not in got.stderr


def test_lifecycle_sh_node_not_on_the_graph_exits_1_naming_node_namespace_and_domain(ros_domain):
    got = lifecycle_sh("--domain", str(ros_domain), "--timeout", "2", "controller_node", "get")
    assert got.returncode == 1, got
    assert (f"lifecycle.sh: node /affine_nh/controller_node not found on the graph within 2 s (namespace /affine_nh, "
            f"ROS_DOMAIN_ID={ros_domain})") in got.stderr
    assert "Traceback" not in got.stderr


def test_run_sim_reports_transitions_and_lifecycle_sh_works_against_it(tmp_path):
    marker = uuid.uuid4().hex
    stdout, stderr = tmp_path / "run.stdout", tmp_path / "run.stderr"
    run = subprocess.Popen([str(RUN_SIM), "--mode", "realtime", "--duration", "60", "--no-record", "--out",
                            str(tmp_path / "run")], stdout=open(stdout, "wb"), stderr=open(stderr, "wb"),
                           stdin=subprocess.DEVNULL, env=user_env(AFFINE_NH_TEST_MARKER=marker), start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while "controller_node: configure" not in stdout.read_text() and run.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.2)
        text = stdout.read_text()
        assert "[run_sim] controller_node: configure -> inactive, activate -> active\n" in text, text + stderr.read_text()
        domain = re.search(r"ROS_DOMAIN_ID=(\d+)", text).group(1)
        got = lifecycle_sh("--domain", domain, "controller_node", "get")
        assert got.returncode == 0, got
        assert got.stdout.startswith("controller_node: state active (allowed: "), got
        got = lifecycle_sh("--domain", domain, "controller_node", "deactivate")
        assert got.returncode == 0 and got.stdout == "controller_node: deactivate -> inactive\n", got
        assert run.poll() is None, "run_sim.sh ended when its controller was deactivated"
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGINT)
        rc = run.wait(timeout=60)
    assert rc == 130, stderr.read_text()
    assert_no_orphans(marker, stderr)
