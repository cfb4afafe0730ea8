"""scripts/run_sim.sh as a user meets it: bad --set/--config rejected before any node starts, a node
that cannot start fails the run at once, and Ctrl-C during a recorded run leaves a finalised,
readable bag and no process behind."""
from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest
from mcap.reader import make_reader

from test_run_sim import RUN_SIM, assert_no_orphans, run_sim_as_user, start_run_sim, wait_run_sim, wait_until

pytestmark = pytest.mark.ros


@pytest.mark.parametrize("args, named", [
    (["--set", "controler.ks=2"], "unknown section 'controler'"),     # misspelt section: ROS would ignore it
    (["--set", "controller.kss=2"], "controller.kss: unknown key"),
    (["--set", "controller.ks=nan"], "controller.ks: must be a number"),
    (["--set", "controller.ks=-1"], "controller.ks: must be > 0"),
    (["--plant", "mavlink", "--set", "controller.boundary_layer=-0.1"], "controller.boundary_layer: must be"),
    (["--set", "run.measurement_noise=0.01"], "run.seed: must be set"),
    (["--set", "run.actuation_delay=0.0005"], "run.actuation_delay: must be >= 0 and a whole number"),
])
def test_bad_set_is_rejected_before_any_node(tmp_path, ros_domain, args, named):
    out = tmp_path / "run"
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain))
    res = subprocess.run([str(RUN_SIM), "--out", str(out), *args], capture_output=True, text=True,
                         timeout=120, env=env, stdin=subprocess.DEVNULL)
    assert res.returncode == 2, res.stdout + res.stderr
    assert named in res.stderr, res.stderr
    assert "started" not in res.stdout, res.stdout           # no node was started
    assert not out.exists()                                   # and no empty run directory is left


@pytest.mark.parametrize("args, said", [
    (["--plant", "mavlink", "--set", "mavlink.urll=udpin:127.0.0.1:14650"],
     "--set mavlink.urll=udpin:127.0.0.1:14650: no node has a parameter 'mavlink.urll'; did you mean mavlink.url?"),
    (["--plant", "mavlink", "--set", "vehicle.half_bem=0.4"],
     "--set vehicle.half_bem=0.4: no node has a parameter 'vehicle.half_bem'; did you mean vehicle.half_beam?"),
    (["--set", "mavlink.url=udpin:127.0.0.1:14650"],       # no vehicle bridge in a simulated run
     "--set mavlink.url=udpin:127.0.0.1:14650: no node of the run (plant_node, controller_node, trajectory_node) "
     "has a parameter 'mavlink.url'; it is a parameter of vehicle_bridge"),
])
def test_a_misspelt_bridge_key_gets_the_nearest_name(tmp_path, args, said):
    """mavlink.*/vehicle.* keys are checked against parameters.yaml like the others (before, a misspelt one
    was passed to the bridge, which ignored it); the user's environment: no ROS_DOMAIN_ID."""
    res = run_sim_as_user(tmp_path, *args)
    assert res.returncode == 2, res.stdout + res.stderr
    assert f"run_sim.sh: {said}" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr and "started" not in res.stdout, res.stdout + res.stderr
    assert not (tmp_path / "run").exists()


def test_config_with_unknown_key_is_rejected(tmp_path, ros_domain):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("run:\n  duration: 2\n  bogus: 1\n")
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain))
    res = subprocess.run([str(RUN_SIM), "--out", str(tmp_path / "run"), "--config", str(cfg)],
                         capture_output=True, text=True, timeout=120, env=env, stdin=subprocess.DEVNULL)
    assert res.returncode == 2, res.stdout + res.stderr
    assert str(cfg) in res.stderr and "run.bogus: unknown key" in res.stderr, res.stderr


def test_a_node_that_cannot_start_fails_the_run_before_the_plant(tmp_path, ros_domain):
    """A node parameter rejected at start-up: run_sim.sh names the node and its message, starts no plant.
    (cpu_affinity: a value the schema cannot check before the nodes start; trigger=foo, once used here, is.)"""
    proc, marker, log = start_run_sim(tmp_path, ros_domain, "--set", "cpu_affinity=abc")
    rc, out = wait_run_sim(proc, log, timeout=150)
    assert rc == 2, out                                       # bad input, as the node's own exit status
    assert "controller_node (pid" in out and "exited with status 2" in out, out
    assert "parameter cpu_affinity: expected CPU numbers like '0,1', got 'abc'" in out, out
    assert "started plant_node" not in out, out     # it used to wait 60 s for the recorder, then start it
    assert_no_orphans(marker, log)


def test_ctrl_c_during_a_recorded_run_finalises_the_bag(tmp_path, ros_domain):
    proc, marker, log = start_run_sim(tmp_path, ros_domain, "--duration", "60")
    try:
        wait_until(lambda: "plant: t = 1.000 s" in log.read_text(errors="replace"), 180, "1 s simulated", log)
        os.killpg(proc.pid, signal.SIGINT)         # Ctrl-C: the terminal signals the whole group
        rc = proc.wait(timeout=90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    text = log.read_text(errors="replace")
    assert rc == 130, text
    bag = tmp_path / "run" / "bag"
    assert f"bag of the run so far: {bag}" in text and "bag finalised" in text, text
    assert (bag / "metadata.yaml").is_file()
    with open(bag / "bag_0.mcap", "rb") as f:       # complete file: summary and footer present
        summary = make_reader(f).get_summary()
    counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
    assert counts.get("/affine_nh/state", 0) >= 1000, counts     # at least the first simulated second
    assert_no_orphans(marker, log)
