"""run_sim.sh's up-front refusals (issue 10, trial 3 items 36, 17, 20, 22, 31), as a user meets them: no
ROS_DOMAIN_ID set, stderr read, exit 2 before any node starts or the output directory is touched, and
nothing left behind."""
from __future__ import annotations

import os
import subprocess
import uuid

import pytest
from helpers import assert_no_orphans
from test_run_sim import RUN_SIM, wait_until
from test_run_sim_failures import Run, _kill_leftovers  # noqa: F401 - the autouse fixture stops every run

pytestmark = pytest.mark.ros


@pytest.mark.parametrize("case", ["fifo config", "value forgotten", "missing rmw", "bad discovery range"])
def test_bad_input_is_refused_before_the_run(tmp_path, monkeypatch, case):
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    args, text = {
        "fifo config": (("--config", str(fifo)), f"run_sim.sh: --config: is not a regular file: {fifo}"),  # was "no such file"
        "value forgotten": (("--duration", "--out", str(tmp_path / "r2")), "run_sim.sh: --duration needs a value, got '--out'"),
        "missing rmw": ((), "run_sim.sh: RMW_IMPLEMENTATION=rmw_nonexistent_cpp is not installed (installed: "),
        "bad discovery range": ((), "run_sim.sh: ROS_AUTOMATIC_DISCOVERY_RANGE='bogus' is not OFF, LOCALHOST, SUBNET"),
    }[case]
    if case == "missing rmw":
        monkeypatch.setenv("RMW_IMPLEMENTATION", "rmw_nonexistent_cpp")
    if case == "bad discovery range":
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "bogus")
    run = Run(tmp_path, *args, "--duration", "1")
    assert run.wait(90) == 2, run.stdout + run.stderr
    assert run.stderr.startswith(text), run.stderr
    assert "setup.sh failed" not in run.stderr and "Traceback" not in run.stderr, run.stderr
    assert [line for line in run.stderr.splitlines() if not line.startswith("try: ")] == [run.stderr.splitlines()[0]]
    assert not run.out.exists()        # nothing created
    run.assert_nothing_left()


def test_a_second_run_on_the_same_out_is_refused_at_once(tmp_path, monkeypatch):
    """Trial 3 item 31: both ran into one directory; the second failed late, quoting the first's log."""
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    first = Run(tmp_path, "--duration", "3", out="same")
    wait_until(lambda: (first.out / "logs").is_dir(), 120, "the first run's logs directory", first.stderr_path)
    marker = uuid.uuid4().hex
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["AFFINE_NH_TEST_MARKER"] = marker
    logs_before = sorted(p.name for p in (first.out / "logs").iterdir())
    second = subprocess.run([str(RUN_SIM), "--out", str(first.out), "--duration", "3"], capture_output=True,
                            text=True, timeout=60, env=env, stdin=subprocess.DEVNULL)
    assert second.returncode == 2, second.stdout + second.stderr
    assert second.stderr.strip() == (f"run_sim.sh: --out {first.out} is being written by another run (pid "
                                      f"{first.proc.pid}: run_sim.sh --out {first.out}); wait for it to end, or "
                                      "choose another --out"), second.stderr
    assert second.stdout == ""
    assert_no_orphans(marker, first.stderr_path)
    assert first.wait(240) == 0, first.stdout + first.stderr        # the first run is unharmed
    assert "run complete" in first.stdout and (first.out / "summary.json").is_file()
    assert set(logs_before) <= {p.name for p in (first.out / "logs").iterdir()}
    first.assert_nothing_left()


@pytest.mark.parametrize("script, args, text", [
    ("replay.sh", ("BAG", "--controller", "--config", "--set", "controller.ks=2"), "replay.sh: --config needs a file, got '--set'"),
    ("replay.sh", ("BAG", "--rate", "--loop"), "replay.sh: --rate needs a factor, got '--loop'"),
    ("hosts.sh", ("--prefix", "--owner", "1", "up", "a"), "hosts.sh: --prefix needs a value, got '--owner'"),
])
def test_other_scripts_refuse_an_option_as_a_value(tmp_path, script, args, text):
    """The same check in every script that parses options by hand (trial 3 item 17)."""
    marker = uuid.uuid4().hex
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["AFFINE_NH_TEST_MARKER"] = marker
    proc = subprocess.run([str(RUN_SIM.parent / script), *[str(tmp_path) if a == "BAG" else a for a in args]],
                          capture_output=True, text=True, timeout=60, env=env, stdin=subprocess.DEVNULL)
    (tmp_path / "err").write_text(proc.stderr)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith(text), proc.stderr
    assert_no_orphans(marker, tmp_path / "err")
