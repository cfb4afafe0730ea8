"""vehicle_bridge as a managed node against the vehicle emulator (real MAVLink over UDP, real DDS):
no state and no thrust while unconfigured or inactive, commands once active, neutral and disarm on
deactivate (docs/interfaces.md, "Lifecycle")."""

from __future__ import annotations

import time

import pytest

from helpers import lifecycle_process
from mavlink_helpers import Probe, bridge_args, free_udp_port, read_record, start_emulator

pytestmark = pytest.mark.ros

TARGET = "/affine_nh/vehicle_bridge"
ARM_DISARM = 400            # MAV_CMD_COMPONENT_ARM_DISARM


@pytest.fixture
def probe(ros_domain):
    from affine_nh_msgs.msg import BridgeStatus, ConstrainedState
    from sensor_msgs.msg import Joy
    p = Probe()
    p.record("state", ConstrainedState)
    p.record("bridge_status", BridgeStatus)
    p.record("vehicle/command", Joy)
    yield p
    p.close()


def _transition(ros_domain, *commands: str) -> str:
    proc = lifecycle_process(TARGET, *commands, domain_id=ros_domain)
    assert proc.wait(60) == 0, proc.describe()
    return proc.output()


def _command_for(probe, seconds: float, tau=(2.0, 0.5)) -> None:
    """Publish a fresh ControlInput at 50 Hz for `seconds` (what an active controller would send)."""
    from affine_nh_msgs.msg import ControlInput
    publisher = probe.publisher("control_input", ControlInput)
    msg = ControlInput()
    end = time.monotonic() + seconds
    sequence = 0
    while time.monotonic() < end:
        now_ns = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns, 1_000_000_000)
        msg.state_stamp = msg.header.stamp
        msg.tau = [float(v) for v in tau]
        msg.sequence = sequence
        sequence += 1
        publisher.publish(msg)
        time.sleep(0.02)


def test_bridge_commands_only_while_active_and_disarms_on_deactivate(ros_process, probe, ros_domain, tmp_path):
    port = free_udp_port()
    bridge = ros_process("affine_nh_sim", "vehicle_bridge", *bridge_args(port), activate=False)
    bridge.wait_for_output("unconfigured: waiting for configure", timeout=60)
    record = tmp_path / "emulator.jsonl"
    start_emulator(ros_process, port, record)

    # unconfigured: no link, nothing published
    _command_for(probe, 1.0)
    assert probe.get("state") == [] and probe.get("vehicle/command") == [] and probe.get("bridge_status") == []

    # inactive: the link is up (telemetry read, GCS heartbeat), but no state and no command leave the bridge
    assert "vehicle_bridge: configure -> inactive" in _transition(ros_domain, "configure")
    bridge.wait_for_output("MAVLink connection opened", timeout=30)
    probe.wait_for(lambda: any(m.link_up for _, m in probe.get("bridge_status")), 20, "link up while inactive")
    _command_for(probe, 2.0)
    assert probe.get("state") == [] and probe.get("vehicle/command") == []
    inactive_status = probe.get("bridge_status")[-1][1]
    assert inactive_status.detail.startswith("inactive: no state published, no commands sent")
    rows = [r for r in read_record(record) if r["event"] == "state"]
    assert rows and all(r["u"] == [0.0, 0.0] for r in rows), "the vessel got a command while the bridge was inactive"

    # active: state and thrust
    assert "vehicle_bridge: activate -> active" in _transition(ros_domain, "activate")
    _command_for(probe, 2.0)
    commands = probe.get("vehicle/command")
    assert len(probe.get("state")) > 20 and len(commands) > 20
    assert any(abs(m.axes[0]) > 0.01 for _, m in commands), "no thrust commanded while active"
    assert any(r["event"] == "state" and r["u"] != [0.0, 0.0] for r in read_record(record))

    # deactivate: one neutral command, a disarm, and then silence however many ControlInputs come
    assert "vehicle_bridge: deactivate -> inactive" in _transition(ros_domain, "deactivate")
    deactivated = time.time()
    _command_for(probe, 2.0)
    commands = probe.get("vehicle/command")
    last_wall, last = commands[-1]
    assert list(last.axes) == [0.0, 0.0], f"the last command before inactive is not neutral: {last.axes}"
    assert last_wall < deactivated + 0.5, "a command left the bridge after deactivate"
    assert probe.get("state")[-1][0] < deactivated + 0.5, "state published after deactivate"
    emulator = read_record(record)
    disarms = [r for r in emulator if r["event"] == "command_long" and r["command"] == ARM_DISARM and r["param1"] == 0]
    assert disarms, "no MAV_CMD_COMPONENT_ARM_DISARM(0) reached the vehicle"
    final = [r for r in emulator if r["event"] == "state"][-1]
    assert final["armed"] is False and final["u"] == [0.0, 0.0]
    assert "deactivated: neutral thrust sent, disarm sent" in bridge.output()

    # cleanup closes the link; the node stays up and can be configured again
    assert "vehicle_bridge: cleanup -> unconfigured" in _transition(ros_domain, "cleanup")
    assert bridge.running


def test_bridge_shut_down_stops_the_vehicle_and_ends_its_process(ros_process, probe, ros_domain, tmp_path):
    """shutdown (-> finalized) while active: one neutral command and a disarm, as deactivate, then the process
    ends with status 1 and one line saying why; it stayed alive, finalized, until a signal before
    (issue 10 trial 2, item 17: a finalized node can never act again)."""
    port = free_udp_port()
    bridge = ros_process("affine_nh_sim", "vehicle_bridge", *bridge_args(port), activate=False)
    bridge.wait_for_output("unconfigured: waiting for configure", timeout=60)
    record = tmp_path / "emulator.jsonl"
    start_emulator(ros_process, port, record)
    assert "vehicle_bridge: configure -> inactive, activate -> active" in _transition(ros_domain, "configure", "activate")
    bridge.wait_for_output("MAVLink connection opened", timeout=30)
    _command_for(probe, 2.0)
    assert any(abs(m.axes[0]) > 0.01 for _, m in probe.get("vehicle/command")), "no thrust commanded while active"

    assert _transition(ros_domain, "shutdown").endswith("vehicle_bridge: shutdown -> finalized\n")
    assert bridge.wait(30) == 1, bridge.describe()
    out = bridge.output()
    assert "shutting down: neutral thrust sent, disarm sent" in out
    assert "shut down through its lifecycle (finalized): it can never act again; ending the process with status 1" in out
    assert "Traceback" not in out
    commands = probe.get("vehicle/command")
    assert list(commands[-1][1].axes) == [0.0, 0.0], f"the last command is not neutral: {commands[-1][1].axes}"
    emulator = read_record(record)
    assert [r for r in emulator if r["event"] == "command_long" and r["command"] == ARM_DISARM and r["param1"] == 0], \
        "no MAV_CMD_COMPONENT_ARM_DISARM(0) reached the vehicle"
