"""affine_nh_ros.executor's safe stop of managed nodes, with a small managed node in a real process (real
DDS): SIGHUP deactivates an active node like SIGINT/SIGTERM (exit 0; the bridge with those two:
test/mavlink/test_bridge_safe_stop.py), the deactivate's last sample reaches a reader, an inactive
node is left alone, and a deactivate that hangs (a vehicle link that is gone) does not hang the exit."""
from __future__ import annotations

import signal
import subprocess
import sys

import pytest

pytest.importorskip("rclpy")

pytestmark = pytest.mark.ros

MANAGED = '''
import sys, time
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from std_msgs.msg import String
from affine_nh_ros.executor import run_node

HANG = float(sys.argv[1])
ACTIVATE = sys.argv[2] == "activate"

class Managed(LifecycleNode):
    def __init__(self):
        super().__init__("safe_stop_probe")
        self.trigger_configure()
        if ACTIVATE:
            self.trigger_activate()
        print("ready", flush=True)
        self.matched = self.create_timer(0.05, self.on_timer)
        self.spinning = False

    def on_timer(self):
        if not self.spinning:                  # a signal from here on is the running node's
            self.spinning = True
            print("spinning", flush=True)
        if self.pub.get_subscription_count() > 0:
            print("matched", flush=True)
            self.destroy_timer(self.matched)

    def on_configure(self, state):
        self.pub = self.create_lifecycle_publisher(String, "safe_stop_last", 10)
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        self.pub.publish(String(data="neutral"))
        print("on_deactivate ran", flush=True)
        time.sleep(HANG)
        return super().on_deactivate(state)

sys.exit(run_node(Managed))
'''


def _start(tmp_path, hang: float, activate: bool = True) -> subprocess.Popen:
    script = tmp_path / "managed.py"
    script.write_text(MANAGED)
    proc = subprocess.Popen([sys.executable, str(script), str(hang), "activate" if activate else "configure"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    assert proc.stdout.readline() == "ready\n", proc.stderr.read()
    assert proc.stdout.readline() == "spinning\n", proc.stderr.read()
    return proc


def _stop(proc: subprocess.Popen, sig: int) -> tuple[int, str, str]:
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"still running 30 s after {signal.Signals(sig).name}:\n{out}{err}") from None
    return proc.returncode, out, err


def test_sighup_deactivates_an_active_node_and_its_last_sample_is_delivered(tmp_path, ros_domain):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import String
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("safe_stop_reader", context=context)
    got = []
    node.create_subscription(String, "safe_stop_last", lambda m: got.append(m.data),
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        proc = _start(tmp_path, hang=0.0)
        assert proc.stdout.readline() == "matched\n"     # the writer has matched this reader
        rc, out, err = _stop(proc, signal.SIGHUP)
        for _ in range(50):
            executor.spin_once(timeout_sec=0.1)
            if got:
                break
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
    assert rc == 0, out + err
    assert "on_deactivate ran" in out
    assert "SIGHUP: deactivating (the safe stop before the process exits)" in err, err
    assert got == ["neutral"], f"the deactivate's sample did not reach the reader: {got}\n{err}"
    assert "Traceback" not in err


def test_an_inactive_node_is_not_transitioned(tmp_path, ros_domain):
    rc, out, err = _stop(_start(tmp_path, hang=0.0, activate=False), signal.SIGINT)
    assert rc == 0, out + err
    assert "on_deactivate ran" not in out and "deactivating" not in err, out + err


def test_a_hanging_deactivate_does_not_hang_the_exit(tmp_path, ros_domain):
    rc, out, err = _stop(_start(tmp_path, hang=120.0), signal.SIGTERM)
    assert rc == 0, out + err
    assert "on_deactivate ran" in out
    assert ("SIGTERM: the deactivate transition did not end within 3 s; exiting anyway "
            "(a vehicle's own failsafe must act)") in err, err
    assert "Traceback" not in err


READER = '''
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("safe_stop_stalled_reader")
node.create_subscription(String, "safe_stop_last", lambda m: None,
                         QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
print("subscribed", flush=True)
rclpy.spin(node)
'''


def test_a_stalled_reader_holds_the_safe_stop_at_most_the_ack_timeout(tmp_path, ros_domain):
    """A reader that never acknowledges (an overloaded recorder; here SIGSTOPped) once held the safe stop for the
    whole SAFE_STOP_TIMEOUT ("not acknowledged after 2.99858 s"), and with the teardown a controller went past
    run_sim.sh's 5 s to SIGTERM (issue 10 trial 2, item 14): the wait for acknowledgements is bounded by
    SAFE_STOP_ACK_TIMEOUT, the deactivate itself still runs (its sample is published)."""
    from affine_nh_ros.executor import SAFE_STOP_ACK_TIMEOUT, SAFE_STOP_TIMEOUT
    assert SAFE_STOP_ACK_TIMEOUT < SAFE_STOP_TIMEOUT
    script = tmp_path / "reader.py"
    script.write_text(READER)
    reader = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, stdin=subprocess.DEVNULL)
    try:
        assert reader.stdout.readline() == "subscribed\n", reader.stderr.read()
        proc = _start(tmp_path, hang=0.0)
        assert proc.stdout.readline() == "matched\n"
        reader.send_signal(signal.SIGSTOP)
        rc, out, err = _stop(proc, signal.SIGINT)
    finally:
        reader.send_signal(signal.SIGCONT)
        reader.kill()
        reader.communicate()
    assert rc == 0, out + err
    assert "on_deactivate ran" in out
    assert f"exiting with samples not acknowledged after {SAFE_STOP_ACK_TIMEOUT:g} s on /safe_stop_last" in err, err
    assert "not acknowledged after 2." not in err and "Traceback" not in err, err


HUNG_DESTROY = '''
import sys, time
from rclpy.node import Node
from affine_nh_ros.executor import run_node

class HungExit(Node):
    def __init__(self):
        super().__init__("hung_exit_probe")
        self.create_timer(0.05, self.on_timer)
        self.spinning = False

    def on_timer(self):
        if not self.spinning:
            self.spinning = True
            print("spinning", flush=True)

    def destroy_node(self):                    # a shutdown that never ends (a hung middleware)
        time.sleep(1000)

sys.exit(run_node(HungExit))
'''


def test_a_shutdown_that_hangs_ends_at_the_exit_deadline_naming_the_node(tmp_path, ros_domain):
    """Past the safe stop, each node's flush and EXIT_MARGIN after the stop signal, a process whose shutdown
    hangs exits with status 1 saying so: a node of a killed run_sim.sh (SIGTERM from PR_SET_PDEATHSIG,
    nobody left to SIGKILL it) was left running in a fresh-clone CI run."""
    from affine_nh_ros.executor import EXIT_MARGIN, FLUSH_TIMEOUT, SAFE_STOP_TIMEOUT
    script = tmp_path / "hung.py"
    script.write_text(HUNG_DESTROY)
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)
    assert proc.stdout.readline() == "spinning\n", proc.stderr.read()
    proc.send_signal(signal.SIGTERM)
    try:
        out, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"still running 120 s after SIGTERM:\n{out}{err}") from None
    deadline = SAFE_STOP_TIMEOUT + FLUSH_TIMEOUT + EXIT_MARGIN
    assert proc.returncode == 1, out + err
    assert (f"hung_exit_probe: still not exited {deadline:g} s after the stop began (a hung shutdown); "
            "exiting now with status 1") in err, err
