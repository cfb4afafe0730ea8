"""System files through the node suite: the sled on a conveyor (config/sled_on_conveyor.yaml, a system
the nodes know only from its file) and a rolling disk with other n and m (n = 4, m = 2, two
multipliers; test/systems/) run lock-step over real DDS each equal their offline run."""
from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("affine_nh_msgs.msg")

from affine_nh_core.closed_loop import run_closed_loop  # noqa: E402
from affine_nh_core.config import load_config  # noqa: E402
from affine_nh_msgs.msg import ConstrainedState, ControlInput, ControllerStatus  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from nodes_probe import NS, Probe  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

pytestmark = pytest.mark.ros

SYSTEMS = [("config/sled_on_conveyor.yaml", "1.5", "sled_on_conveyor"),
           ("test/systems/rolling_disk.yaml", "1.0", "rolling_disk_on_conveyor")]


def _k(stamp, rate: float) -> int:
    return round((stamp.sec * 1_000_000_000 + stamp.nanosec) * 1e-9 * rate)


@pytest.mark.parametrize("REPO_CONFIG, DURATION, name", SYSTEMS, ids=[s[2] for s in SYSTEMS])
def test_lockstep_run_of_a_system_file_equals_offline(ros_process, tmp_path, monkeypatch, REPO_CONFIG, DURATION,
                                                      name):
    monkeypatch.setenv("AFFINE_NH_CACHE_DIR", str(tmp_path / "cache"))   # the nodes derive (or share) it here
    config = load_config(REPO_CONFIG, {"run.duration": float(DURATION)})
    offline = run_closed_loop(config)
    K, rate = config.samples, config.run.control_rate_hz
    args = ("-p", f"config_file:={REPO_CONFIG}", "-p", f"run.duration:={DURATION}", "-p", "mode:=lockstep")
    with Probe() as probe:
        probe.record(f"{NS}/control_input", ControlInput)
        probe.record(f"{NS}/controller_status", ControllerStatus)
        probe.record(f"{NS}/state", ConstrainedState)
        # wait_for_recorder: the plant starts once a recorder's readers of state, pose, odom, /clock match
        probe.record(f"{NS}/pose", PoseStamped)
        probe.record(f"{NS}/odom", Odometry)
        probe.record("/clock", Clock)
        ros_process("affine_nh_controller", "controller_node", "--ros-args", *args)
        ros_process("affine_nh_controller", "trajectory_node", "--ros-args", *args)
        probe.wait_for_publisher(f"{NS}/control_input")
        probe.wait_for_publisher(f"{NS}/reference")
        time.sleep(1.0)
        plant = ros_process("affine_nh_sim", "plant_node", "--ros-args", *args, "-p", "wait_for_recorder:=true")
        assert plant.wait(timeout=240) == 0, plant.describe()
        probe.wait_for(lambda: probe.count(f"{NS}/controller_status") >= K and probe.count(f"{NS}/state") >= K,
                       10.0, "the last messages")
        controls, states = probe.messages(f"{NS}/control_input"), probe.messages(f"{NS}/state")
    tau = {_k(m.state_stamp, rate): np.array(m.tau) for m in controls}
    q = {_k(m.header.stamp, rate): np.array(m.q) for m in states}
    assert sorted(tau) == list(range(K)) and sorted(q) == list(range(K))
    assert {m.system for m in states} == {name}
    assert {len(m.q) for m in states} == {offline.q.shape[1]} and {len(m.multiplier) for m in states} == {
        offline.multiplier.shape[1]}
    tau_err = np.max(np.abs(np.array([tau[k] for k in range(K)]) - offline.tau))
    q_err = np.max(np.abs(np.array([q[k] for k in range(K)]) - offline.q))
    print(f"\n{name} lock-step: max |tau_ros - tau_offline| = {tau_err:.3g}, max |q_ros - q_offline| = {q_err:.3g}")
    assert tau_err <= 1e-9 and q_err <= 1e-9
    assert np.max(np.abs([m.constraint_residual for m in states])) < 1e-9


@pytest.mark.parametrize("executable", ["plant_node", "controller_node"])
def test_bad_system_file_stops_the_node_naming_file_and_entry(ros_process, tmp_path, executable):
    """A system file with a malformed constraint: the node exits 2 with one message naming the file and
    the entry (no traceback), whether it simulates the system or controls it."""
    from pathlib import Path
    good = Path(__file__).resolve().parents[2] / "config" / "systems" / "boat_on_river.yaml"
    bad = tmp_path / "bad_boat.yaml"
    bad.write_text(good.read_text().replace("= c*x*cos(theta)", "= c*x*cos(theta"))
    package = "affine_nh_sim" if executable == "plant_node" else "affine_nh_controller"
    proc = ros_process(package, executable, "--ros-args", "-p", f"plant.system:=file:{bad}")
    assert proc.wait(timeout=60) == 2, proc.describe()
    out = proc.output()
    assert f"{executable}: cannot start: parameter {bad}: constraints[0]: malformed expression" in out, out
    assert "Traceback" not in out
