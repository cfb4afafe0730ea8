"""Composition (issue 12 item 5): the nodes take keyword arguments, and `run_sim.sh --processes one` runs
plant, controller and trajectory in one process on one executor.

- a node constructed with a name, a namespace and parameter overrides takes them (and its role's defaults)
- --processes one reproduces the three-process lock-step tau sequence exactly, and the offline loop to 0.0
- a composed node that fails is named with the right exit code (refused parameter: 2, graph guard: 1),
  in the user's environment (no ROS_DOMAIN_ID), stderr read, no process left behind
"""
from __future__ import annotations

import re
import sys

import numpy as np
import pytest

pytest.importorskip("rclpy")

from test_run_sim_failures import (PUBLISHER, Run, _assert_marked_mixed, _default_environment,  # noqa: E402,F401
                                  _kill_leftovers)

pytestmark = pytest.mark.ros


# ---- constructors -------------------------------------------------------------------------------
@pytest.fixture
def context(ros_domain):
    import rclpy
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx, domain_id=ros_domain)
    yield ctx
    ctx.try_shutdown()


def test_nodes_take_name_namespace_and_parameter_overrides(context):
    from affine_nh_controller.controller_node import ControllerNode
    from affine_nh_controller.trajectory_node import TrajectoryNode
    from affine_nh_sim.plant_node import PlantNode
    from rclpy.parameter import Parameter
    made = []
    try:
        plant = PlantNode("plant_b", namespace="/boat2", context=context, parameter_overrides=[
            Parameter("run.duration", value=0.5), Parameter("mode", value="realtime"),
            Parameter("pose_rate_hz", value=10.0)])
        made.append(plant)
        assert (plant.get_name(), plant.get_namespace()) == ("plant_b", "/boat2")
        assert plant.state_pub.topic_name == "/boat2/state"
        assert plant.samples == 500 and plant.mode == "realtime" and plant.pose_rate_hz == 10.0
        assert plant.stop_at_duration is True          # plant_node's default (the bridge's is false), by role
        controller = ControllerNode("ctrl_b", namespace="/boat2", context=context, parameter_overrides=[
            Parameter("controller.ks", value=2.5), Parameter("trigger", value="arrival")])
        made.append(controller)
        assert controller.get_fully_qualified_name() == "/boat2/ctrl_b"
        assert controller.get_parameter("controller.ks").value == 2.5
        assert controller.get_parameter("trigger").value == "arrival"
        trajectory = TrajectoryNode(namespace="/boat3", context=context)
        made.append(trajectory)
        assert trajectory.get_fully_qualified_name() == "/boat3/trajectory_node"
        default = PlantNode(context=context)           # today's construction: name and namespace unchanged
        made.append(default)
        assert default.get_fully_qualified_name() == "/affine_nh/plant_node" and default.mode == "lockstep"
    finally:
        for node in made:
            node.destroy_node()


def test_recorder_and_replay_take_a_name_and_overrides(context, tmp_path):
    from affine_nh_bag_nodes.recorder_node import RecorderNode
    from affine_nh_bag_nodes.replay_node import ReplayNode
    from rclpy.parameter import Parameter
    recorder = RecorderNode("rec_b", namespace="/boat2", context=context,
                            parameter_overrides=[Parameter("output", value=str(tmp_path / "bag")),
                                                 Parameter("suite", value=True)])
    try:
        assert recorder.get_fully_qualified_name() == "/boat2/rec_b" and recorder.output == str(tmp_path / "bag")
    finally:
        recorder.finish()
        recorder.destroy_node()
    replay = ReplayNode("replay_b", context=context,
                        parameter_overrides=[Parameter("bag", value=str(tmp_path / "bag")), Parameter("rate", value=2.0)])
    try:
        assert replay.get_name() == "replay_b" and replay.rate == 2.0
    finally:
        replay.destroy_node()


# ---- one process against three ------------------------------------------------------------------
def control_taus(bag) -> np.ndarray:
    """The recorded ControlInput tau per control period k (state_stamp = t_k), one answer per k."""
    from affine_nh_bag.analysis import CONTROL, pick_topic
    from affine_nh_bag.bagfile import BagReader
    reader = BagReader(bag)
    by_k: dict[int, tuple] = {}
    for _, _, _, msg in reader.messages(topics=[pick_topic(reader, CONTROL)], decode=True):
        k = round((msg.state_stamp.sec * 10**9 + msg.state_stamp.nanosec) * 1e-6)   # 1 kHz
        tau = tuple(msg.tau)
        assert by_k.setdefault(k, tau) == tau, f"two different taus for t_{k}"
    assert sorted(by_k) == list(range(len(by_k))), "a control period is missing from the bag"
    return np.array([by_k[k] for k in range(len(by_k))])


def test_one_process_reproduces_the_three_process_lockstep_run(tmp_path, monkeypatch):
    from affine_nh_core.closed_loop import run_closed_loop
    from affine_nh_core.config import load_config
    _default_environment(monkeypatch)
    taus = {}
    for processes in ("three", "one"):
        run = Run(tmp_path, "--duration", "2", "--processes", processes, out=processes)
        assert run.wait(240) == 0, run.stdout + run.stderr
        assert "plant: run complete: 2.000 s simulated" in run.stdout, run.stdout
        assert (run.out / "summary.json").is_file() and (run.out / "fig5_tau.png").is_file()
        logs = {p.name for p in (run.out / "logs").glob("*.log")}
        assert ({"suite.log"} if processes == "one" else {"plant_node.log", "controller_node.log"}) <= logs, logs
        run.assert_nothing_left()
        taus[processes] = control_taus(run.out / "bag")
    offline = run_closed_loop(load_config(overrides={"run.duration": 2.0}))
    assert taus["one"].shape == taus["three"].shape == offline.tau.shape == (2000, 2)
    assert np.array_equal(taus["one"], taus["three"])
    assert np.max(np.abs(taus["one"] - offline.tau)) == 0.0


# ---- failures of a composed node ----------------------------------------------------------------
def test_a_composed_node_that_refuses_a_parameter_is_named_exit_2(tmp_path, monkeypatch):
    _default_environment(monkeypatch)
    # (a value out of the schema's range is refused before any node starts; a CPU list only the node reads)
    run = Run(tmp_path, "--processes", "one", "--no-record", "--set", "cpu_affinity=abc")
    assert run.wait(120) == 2, run.stdout + run.stderr
    assert re.search(r"run_sim\.sh: controller_node \(pid \d+, suite process\) exited with status 2", run.stderr), \
        run.stderr
    assert "controller_node: cannot start: parameter cpu_affinity: expected CPU numbers like '0,1', got 'abc'" \
        in run.stderr, run.stderr
    run.assert_nothing_left()


def test_a_foreign_publisher_stops_the_composed_run_exit_1(tmp_path, monkeypatch):
    from helpers import RosProcess
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--processes", "one", "--duration", "60")
    stray = None
    try:
        run.wait_for("plant: t = 1.000 s")
        domain = int(re.search(r"ROS_DOMAIN_ID=(\d+)", run.stdout).group(1))   # the one run_sim.sh picked
        stray = RosProcess([sys.executable, str(PUBLISHER), "/affine_nh/state", "state", "10", "100000"],
                           domain_id=domain, log_path=tmp_path / "stray.log", name="stray")
        rc = run.wait(120)
    finally:
        if stray is not None:
            stray.stop()
    assert rc == 1, run.stdout + run.stderr
    assert re.search(r"run_sim\.sh: trajectory_node \(pid \d+, suite process\) exited with status 1", run.stderr), \
        run.stderr
    assert "foreign publisher on /affine_nh/state" in run.stderr and "is not part of this run" in run.stderr, run.stderr
    assert "trajectory_node: ended the run with status 1" in run.stderr, run.stderr
    assert not (run.out / "summary.json").exists()
    _assert_marked_mixed(run, tmp_path, "foreign publisher on /affine_nh/state: node /")
    run.assert_nothing_left()


def test_processes_is_checked_before_any_node_starts(tmp_path, monkeypatch):
    _default_environment(monkeypatch)
    for args, text in ((("--processes", "two"), "--processes must be one or three, got 'two'"),
                       (("--processes", "one", "--plant", "mavlink"), "--processes one composes the simulated plant")):
        run = Run(tmp_path, *args, out=f"bad{len(args)}")
        assert run.wait(60) == 2, run.stdout + run.stderr
        assert text in run.stderr and "started" not in run.stdout, run.stderr


def test_the_default_is_one_process_in_lockstep_and_three_in_realtime(tmp_path, monkeypatch):
    """One process only where it is the same run and faster (lock-step, docs/interfaces.md)."""
    import subprocess
    from test_run_sim import RUN_SIM
    _default_environment(monkeypatch)
    res = subprocess.run([str(RUN_SIM), "--out", str(tmp_path / "lock"), "--duration", "0.5", "--no-record"],
                         capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "processes one" in res.stdout and "started suite" in res.stdout and "started plant_node" not in res.stdout
    assert "plant: run complete: 0.500 s simulated" in res.stdout, res.stdout
    help_text = subprocess.run([str(RUN_SIM), "--help"], capture_output=True, text=True, timeout=30).stdout
    assert "--processes one" in help_text and "three in realtime" in help_text, help_text


def test_a_managed_node_composed_on_the_lean_executor_answers_its_lifecycle_services(context):
    """What run_sim.sh needs to drive configure/activate in one process: a LifecycleNode's services are
    served by the LeanExecutor that spins it with other nodes, under the node's own name."""
    import time
    from affine_nh_ros.executor import LeanExecutor
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from rclpy.lifecycle import LifecycleNode
    from rclpy.node import Node
    managed = LifecycleNode("managed_b", namespace="/affine_nh", context=context)
    other = Node("other_b", namespace="/affine_nh", context=context)
    executor = LeanExecutor(context=context)
    try:
        for node in (managed, other):
            executor.add_node(node)
        get_state = other.create_client(GetState, "/affine_nh/managed_b/get_state")
        change = other.create_client(ChangeState, "/affine_nh/managed_b/change_state")

        def call(client, request):
            future = client.call_async(request)
            deadline = time.monotonic() + 20
            while not future.done() and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.1)
            assert future.done(), f"no answer from {client.srv_name}"
            return future.result()

        assert call(get_state, GetState.Request()).current_state.label == "unconfigured"
        assert call(change, ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE))).success
        assert call(get_state, GetState.Request()).current_state.label == "inactive"
    finally:
        executor.shutdown()
        other.destroy_node()
        managed.destroy_node()


RAISING = '''
import sys
from rclpy.node import Node
from affine_nh_ros.executor import run_nodes

class Quiet(Node):
    def __init__(self):
        super().__init__("quiet_b")

class Raising(Node):
    def __init__(self):
        super().__init__("raising_b")
        self.create_timer(0.05, self.tick)

    def tick(self):
        raise RuntimeError("boom in a callback")

sys.exit(run_nodes([Quiet, Raising]))
'''


def test_a_callback_that_raises_in_one_process_names_its_node_exit_1(tmp_path, ros_domain):
    import subprocess
    script = tmp_path / "raising.py"
    script.write_text(RAISING)
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60,
                         stdin=subprocess.DEVNULL)
    assert res.returncode == 1, res.stdout + res.stderr
    assert res.stderr.strip().splitlines()[-1] == "raising_b: failed: RuntimeError: boom in a callback", res.stderr
