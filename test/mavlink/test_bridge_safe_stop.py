"""An active vehicle bridge told to stop goes to a safe state before its process exits (real MAVLink
over UDP to the emulator, real DDS): SIGINT or SIGTERM -> its deactivate (affine_nh_ros.executor
stop_managed_nodes): one neutral command, then a disarm, exit 0; and the same at run.duration
(stop_at_duration). scripts/run_sim.sh --plant mavlink with Ctrl-C: test_run_sim_mavlink_ctrl_c_*."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
import uuid

import pytest

from helpers import assert_no_orphans, lifecycle_process
from mavlink_helpers import REPO, Probe, bridge_args, free_udp_port, read_record, start_emulator
from test_bridge_lifecycle import ARM_DISARM, TARGET, _command_for

pytestmark = pytest.mark.ros

RUN_SIM = REPO / "scripts" / "run_sim.sh"


@pytest.fixture
def probe(ros_domain):
    from sensor_msgs.msg import Joy
    p = Probe()
    p.record("vehicle/command", Joy)
    yield p
    p.close()


def _neutral_then_disarm(rows: list[dict]) -> dict:
    """The disarm the emulator got, after thrust and with the neutral command already held; nothing after it."""
    disarms = [i for i, r in enumerate(rows) if r["event"] == "command_long" and r["command"] == ARM_DISARM
               and r["param1"] == 0]
    assert len(disarms) == 1, f"{len(disarms)} disarms reached the vehicle (want 1)"
    disarm = rows[disarms[0]]
    before = [r for r in rows[:disarms[0]] if r["event"] == "state"]
    after = [r for r in rows[disarms[0]:] if r["event"] == "state"]
    assert any(r["u"] != [0.0, 0.0] and r["armed"] for r in before), "no thrust before the stop: nothing tested"
    assert disarm["u"] == [0.0, 0.0], f"disarmed while thrust {disarm['u']} was held: no neutral command before it"
    assert all(r["u"] == [0.0, 0.0] and not r["armed"] for r in after), "a command or an arm after the disarm"
    return disarm


def _command_until_thrust(probe, timeout: float = 30.0) -> None:
    """ControlInputs until the bridge commands thrust (DDS discovery of the probe's publisher takes a while)."""
    deadline = time.monotonic() + timeout
    while not any(abs(m.axes[0]) > 0.01 for _, m in probe.get("vehicle/command")):
        assert time.monotonic() < deadline, f"no thrust commanded within {timeout:g} s of activation"
        _command_for(probe, 0.5)
    _command_for(probe, 1.0)


def _active_bridge(ros_process, ros_domain, port: int, record, *extra: str):
    bridge = ros_process("affine_nh_sim", "vehicle_bridge", *bridge_args(port, *extra), activate=False)
    bridge.wait_for_output("unconfigured: waiting for configure", timeout=60)
    start_emulator(ros_process, port, record)
    proc = lifecycle_process(TARGET, "configure", "activate", domain_id=ros_domain)
    assert proc.wait(60) == 0, proc.describe()
    return bridge


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_to_an_active_bridge_sends_neutral_then_disarm_and_exits_0(ros_process, probe, ros_domain, tmp_path,
                                                                          sig):
    port, record = free_udp_port(), tmp_path / "emulator.jsonl"
    bridge = _active_bridge(ros_process, ros_domain, port, record)
    _command_until_thrust(probe)

    bridge.popen.send_signal(sig)
    rc = bridge.wait(30)
    assert rc == 0, bridge.describe()
    _command_for(probe, 0.5)                # a controller still sending: nothing reaches the vehicle
    out = bridge.output()
    name = signal.Signals(sig).name
    assert f"{name}: deactivating (the safe stop before the process exits)" in out, out
    assert "deactivated: neutral thrust sent, disarm sent" in out, out
    assert "Traceback" not in out and "did not end within" not in out, out
    _neutral_then_disarm(read_record(record))
    assert list(probe.get("vehicle/command")[-1][1].axes) == [0.0, 0.0], "the last vehicle/command is not neutral"


def test_bridge_at_run_duration_sends_neutral_then_disarm(ros_process, probe, ros_domain, tmp_path):
    port, record = free_udp_port(), tmp_path / "emulator.jsonl"
    bridge = _active_bridge(ros_process, ros_domain, port, record, "-p", "stop_at_duration:=true",
                            "-p", "run.duration:=5.0")
    deadline = time.monotonic() + 60
    while bridge.running and time.monotonic() < deadline:   # a controller commanding until the bridge ends
        _command_for(probe, 0.5)
    assert bridge.wait(30) == 0, bridge.describe()
    out = bridge.output()
    assert "run complete: 5 s since the first state; stopping (deactivate: neutral thrust, disarm)" in out, out
    assert "the run ended (vehicle_bridge): deactivating" in out, out
    assert "deactivated: neutral thrust sent, disarm sent" in out, out
    _neutral_then_disarm(read_record(record))


def test_run_sim_mavlink_ctrl_c_leaves_the_vehicle_neutral_and_disarmed(tmp_path):
    """Ctrl-C (SIGINT to run_sim.sh's process group, as a terminal sends it) during a --plant mavlink run:
    exit 130, the emulator got neutral then disarm, the bag's last vehicle/command is neutral, nothing left."""
    marker = uuid.uuid4().hex
    out_dir = tmp_path / "run"
    stdout, stderr = tmp_path / "run.stdout", tmp_path / "run.stderr"
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["AFFINE_NH_TEST_MARKER"] = marker
    run = subprocess.Popen([str(RUN_SIM), "--plant", "mavlink", "--duration", "60", "--out", str(out_dir)],
                           stdout=open(stdout, "wb"), stderr=open(stderr, "wb"), stdin=subprocess.DEVNULL, env=env,
                           start_new_session=True)
    try:
        deadline = time.monotonic() + 180
        while not re.search(r"bridge: t = [3-9] s", stdout.read_text()) and run.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.2)
        assert run.poll() is None, stdout.read_text() + stderr.read_text()
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGINT)
        rc = run.wait(timeout=90)
    assert rc == 130, stdout.read_text() + stderr.read_text()
    assert_no_orphans(marker, stderr)
    bridge_log = (out_dir / "logs" / "vehicle_bridge.log").read_text()
    assert "SIGINT: deactivating" in bridge_log and "deactivated: neutral thrust sent, disarm sent" in bridge_log, \
        bridge_log
    _neutral_then_disarm(read_record(out_dir / "vehicle_emulator.jsonl"))
    controller_log = (out_dir / "logs" / "controller_node.log").read_text()
    assert "SIGINT: deactivating" in controller_log and "deactivated: tau = 0 sent" in controller_log, controller_log
    from affine_nh_bag.bagfile import BagReader   # noqa: PLC0415 - needs the built environment
    commands = [m for _, _, _, m in BagReader(out_dir / "bag").messages(topics=["/affine_nh/vehicle/command"],
                                                                        decode=True)]
    assert commands and list(commands[-1].axes) == [0.0, 0.0], "the bag's last vehicle/command is not neutral"


def test_run_sim_mavlink_bridge_deactivated_mid_run_is_not_reported_complete(tmp_path):
    """lifecycle.sh vehicle_bridge deactivate during a --plant mavlink run: the vehicle is stopped (neutral,
    disarm) and the run ends at its duration, but its data end where the bridge stopped publishing: exit 1,
    "data ends at t = ... s of the 12 s run", "complete": false. It exited 0 "run complete" with figures from
    3.46 of 5 s before (issue 10 trial 2, item 18)."""
    import json
    marker = uuid.uuid4().hex
    out_dir = tmp_path / "run"
    stdout, stderr = tmp_path / "run.stdout", tmp_path / "run.stderr"
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["AFFINE_NH_TEST_MARKER"] = marker
    run = subprocess.Popen([str(RUN_SIM), "--plant", "mavlink", "--duration", "12", "--out", str(out_dir)],
                           stdout=open(stdout, "wb"), stderr=open(stderr, "wb"), stdin=subprocess.DEVNULL, env=env,
                           start_new_session=True)
    try:
        deadline = time.monotonic() + 180
        while not re.search(r"bridge: t = [2-9] s", stdout.read_text()) and run.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.2)
        assert run.poll() is None, stdout.read_text() + stderr.read_text()
        domain = stdout.read_text().split("ROS_DOMAIN_ID=", 1)[1].split(",", 1)[0]
        res = subprocess.run([str(REPO / "scripts" / "lifecycle.sh"), "--domain", domain, "vehicle_bridge",
                              "deactivate"], capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stdout + res.stderr
        rc = run.wait(timeout=120)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
    assert rc == 1, stdout.read_text() + stderr.read_text()
    err = stderr.read_text()
    assert "run_sim.sh: the recorded data is incomplete (vehicle_bridge was inactive (deactivated during the run) " \
        "from t = " in err and " s to the end; data ends at t = " in err and " s of the 12 s run" in err, err
    assert "vehicle_bridge.log" in err and "recorder_node.log" not in err, err
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["complete"] is False and summary["data_ends_s"] < 11.0, summary
    assert len(summary["bridge_inactive_s"]) == 1 and summary["controller_inactive_s"] == [], summary
    _neutral_then_disarm(read_record(out_dir / "vehicle_emulator.jsonl"))
    assert_no_orphans(marker, stderr)
