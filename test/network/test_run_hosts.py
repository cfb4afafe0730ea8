"""scripts/run_hosts.sh: run_sim.sh's nodes on three namespaced hosts (plant, ctrl, rec), DDS over
UDP between them; bad placement is exit 2 with a message; no namespace or process is left."""
from __future__ import annotations

import json
import os
import subprocess

import pytest

from netns_hosts import REPO, namespaces, netns_unavailable

pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(netns_unavailable() is not None, reason=str(netns_unavailable()))]
RUN_HOSTS = REPO / "scripts" / "run_hosts.sh"


def user_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    return env


def test_run_hosts_realtime_run_across_three_hosts(tmp_path):
    proc = subprocess.Popen(["bash", str(RUN_HOSTS), "--mode", "realtime", "--duration", "2", "--out",
                             str(tmp_path / "run")], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=user_env())
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, out + err
    prefix = f"anh{proc.pid}-"
    for node, host in (("controller_node", "ctrl"), ("trajectory_node", "ctrl"), ("plant_node", "plant")):
        assert f"started {node} (pid" in out and f"ip netns exec {prefix}{host} " in out, out
    assert "run complete" in out
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary, summary
    info = subprocess.run(["bash", str(REPO / "scripts" / "bag.sh"), "info", "--json", str(tmp_path / "run" / "bag")],
                          capture_output=True, text=True, timeout=120)
    counts = {t["name"]: t["count"] for t in json.loads(info.stdout)["topics"]}
    # 2 s at 1 kHz recorded on a third host: states from the plant host, commands from the controller host
    assert counts["/affine_nh/state"] > 1000 and counts["/affine_nh/control_input"] > 500, counts
    assert namespaces(prefix) == []


@pytest.mark.parametrize("args, message", [
    (["--place", "controller_node=moon"], "unknown host 'moon'"),
    (["--place", "pilot_node=ctrl"], "unknown node 'pilot_node'"),
    (["--rate", "moon=1mbit"], "unknown host 'moon'"),
    (["--plant", "mavlink"], "not supported across hosts"),
])
def test_run_hosts_bad_placement_exit_2(args, message):
    result = subprocess.run(["bash", str(RUN_HOSTS), *args], capture_output=True, text=True, timeout=60,
                            env=user_env())
    assert result.returncode == 2 and message in result.stderr, result
    assert result.stderr.count("\n") <= 2, result.stderr


def test_run_sim_names_a_missing_host(tmp_path):
    env = {**user_env(), "AFFINE_NH_NODE_HOSTS": "controller_node=nohost", "AFFINE_NH_HOSTS_PREFIX": "anhnone-"}
    result = subprocess.run(["bash", str(REPO / "scripts" / "run_sim.sh"), "--no-record", "--duration", "1",
                             "--out", str(tmp_path / "run")], capture_output=True, text=True, timeout=120, env=env)
    assert result.returncode == 1, result
    assert "controller_node is placed on host 'nohost', but no network namespace anhnone-nohost exists" in result.stderr


def test_run_hosts_ctrl_c_stops_the_run_and_removes_the_hosts(tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it): exit 130, the bag of the
    run so far finalised, no namespace and no process left."""
    import signal
    import time

    log = tmp_path / "run_hosts.log"
    proc = subprocess.Popen(["bash", str(RUN_HOSTS), "--mode", "realtime", "--duration", "60", "--set",
                             "run.control_rate_hz=200", "--out", str(tmp_path / "run")], start_new_session=True,
                            stdout=open(log, "w"), stderr=subprocess.STDOUT, env=user_env())
    deadline = time.monotonic() + 120
    while "plant: t = 1.000" not in log.read_text() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGINT)
    assert proc.wait(timeout=90) == 130, log.read_text()
    assert "bag finalised" in log.read_text()
    assert namespaces(f"anh{proc.pid}-") == []
    left = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True).stdout.split()
    assert left == [], left
