"""A MAVLink URL that can never work (bad port, scheme, syntax, host syntax) is exit 2 at start-up with a
message naming the URL and what is wrong: from run_sim.sh --plant mavlink before any node starts, from the
bridge node, and from the emulator (issue 10, item 8). Retries stay for a vehicle that is not there yet
(test_bridge.py::test_url_that_cannot_be_opened)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "test" / "nodes"))
from test_run_sim import RUN_SIM, assert_no_orphans, run_sim_as_user, wait_until  # noqa: E402

pytestmark = pytest.mark.ros

IMPOSSIBLE = [("udpin:127.0.0.1:99999", "port 99999 out of range 1..65535"),
              ("udpin:127.0.0.1:port", "port 'port' is not a number"),
              ("udpin:256.0.0.1:14550", "host '256.0.0.1' is not an IPv4 address"),
              ("udpout:bad_host!:14550", "host 'bad_host!' is neither an IPv4 address nor a valid host name"),
              ("udpout:0.0.0.0:14550", "0.0.0.0 is not a destination"),
              ("serial:/dev/ttyUSB0", "unknown scheme 'serial'"),
              ("/dev/null,57600", "/dev/null is not a serial port (not a terminal device)"),
              ("udpin:127.0.0.1", "expected udpin:HOST:PORT"),
              # a listening URL binds its host: one that is not an address of this machine never works
              ("udpin:nonexistent.invalid:14550", "host 'nonexistent.invalid' does not resolve"),
              ("tcpin:192.0.2.1:5760", "host '192.0.2.1' is not an address of this machine")]


@pytest.mark.parametrize("url, reason", IMPOSSIBLE[:3] + IMPOSSIBLE[-2:])
def test_run_sim_refuses_an_impossible_url_before_any_node(tmp_path, url, reason):
    out = tmp_path / "run"
    res = run_sim_as_user(tmp_path, "--plant", "mavlink", "--mavlink-url", url)   # (before the fix, it ran)
    assert res.returncode == 2, res.stdout + res.stderr
    assert f"MAVLink URL {url!r}: {reason}" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr and "started" not in res.stdout, res.stdout + res.stderr
    assert not out.exists()


@pytest.mark.parametrize("url, reason", IMPOSSIBLE)
def test_bridge_exits_2_on_an_impossible_url(ros_process, url, reason):
    bridge = ros_process("affine_nh_sim", "vehicle_bridge", "--ros-args", "-p", f"mavlink.url:={url}",
                         "-p", "mavlink.reconnect_period:=0.5")
    assert bridge.wait(timeout=60) == 2, bridge.describe()
    out = bridge.output()
    assert f"vehicle_bridge: cannot start: mavlink.url: MAVLink URL {url!r}: {reason}" in out, out
    assert "retrying" not in out and "Traceback" not in out, out


def test_emulator_exits_2_on_an_impossible_url():
    res = subprocess.run(["bash", str(REPO / "scripts" / "vehicle_emulator.sh"), "--url", "udpout:127.0.0.1:99999",
                          "--duration", "1"], capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert res.returncode == 2, res.stderr
    assert "MAVLink URL 'udpout:127.0.0.1:99999': port 99999 out of range" in res.stderr
    assert "Traceback" not in res.stderr


def test_run_sim_warns_while_an_outgoing_host_does_not_resolve(tmp_path):
    """udpout to a name that does not resolve (DNS may come up later on a vehicle): the run waits, but says
    why on its output at once (not after a silent wait), and Ctrl-C leaves nothing behind."""
    out, marker, stdout = tmp_path / "run", uuid.uuid4().hex, tmp_path / "stdout"
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["AFFINE_NH_TEST_MARKER"] = marker
    url = "udpout:nonexistent.invalid:14550"
    run = subprocess.Popen([str(RUN_SIM), "--plant", "mavlink", "--mavlink-url", url, "--out", str(out)],
                           stdout=open(stdout, "wb"), stderr=subprocess.PIPE, text=True, env=env,
                           stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        wait_until(lambda: "does not resolve now" in stdout.read_text(), 120, "the bridge's warning", stdout)
        text = stdout.read_text()
        assert f"vehicle_bridge: MAVLink URL {url!r}: host 'nonexistent.invalid' does not resolve now" in text, text
        assert "started vehicle_emulator" not in text, text
        run.send_signal(signal.SIGINT)
        assert run.wait(timeout=60) == 130, stdout.read_text() + run.stderr.read()
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
        assert_no_orphans(marker, stdout)
