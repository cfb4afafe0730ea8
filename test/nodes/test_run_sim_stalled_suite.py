"""A lock-step suite stopped past its DDS lease (issue 10 trial 3, item 67): the periods it published while
the recorder had dropped it never reach the bag, with no DDS message-lost event; the recorder counts them
from the publisher's sequence numbers (it said "0 lost"), and run_sim.sh says while the stall lasts that
the run makes no progress. All the run's processes get a 2 s lease (test/helpers.py short_lease_profile), so the suite need
not be stopped for the default 20 s.
"""
from __future__ import annotations

import json
import signal
import subprocess

import pytest
from helpers import short_lease_profile
from test_run_sim import REPO, wait_until
from test_run_sim_failures import Run, _default_environment, _kill_leftovers  # noqa: F401 (the fixture)

pytestmark = pytest.mark.ros


def test_a_stopped_lockstep_suite_is_reported_and_what_it_lost_is_counted(tmp_path, monkeypatch):
    """Whether the suite, once resumed, drops the recorder for a moment (and sends periods to no reader) is a
    race of its lease check with the announcements it reads: the run is complete, or incomplete and says so;
    either way every period is in the bag or counted lost (the trial: 4733 recorded, "0 lost")."""
    _default_environment(monkeypatch)
    profile = short_lease_profile(tmp_path)
    monkeypatch.setenv("FASTDDS_DEFAULT_PROFILES_FILE", str(profile))
    run = Run(tmp_path, "--duration", "5", "--processes", "one")
    run.wait_for("plant: t = 2.000 s")
    run.kill_node("suite", signal.SIGSTOP)
    try:
        run.wait_for("matched /affine_nh/state: 0 publisher(s)", log="recorder_node.log")   # the lease ended
        wait_until(lambda: "run_sim.sh: warning: no progress for 10 s (no new line in " in run.stderr, 120,
                   "the stall warning on stderr", run.stderr_path)
    finally:
        run.kill_node("suite", signal.SIGCONT)
    rc = run.wait(240)
    if rc == 1:   # the suite had dropped the recorder for a while after SIGCONT: periods missing, said so
        assert "run_sim.sh: the recorded data is incomplete (no rows for t = " in run.stderr, run.stderr
    else:
        assert rc == 0, run.stdout + run.stderr
    info = subprocess.run([str(REPO / "scripts" / "bag.sh"), "info", str(run.out / "bag"), "--json"],
                          capture_output=True, text=True, timeout=120)
    assert info.returncode == 0, info.stderr
    state = {t["name"]: t for t in json.loads(info.stdout)["topics"]}["/affine_nh/state"]
    assert state["count"] + state["lost"] >= 5000, info.stdout   # every lock-step period: recorded or counted lost
    run.assert_nothing_left()


def test_a_pause_of_the_whole_lockstep_run_is_not_blamed_on_the_controller(tmp_path, monkeypatch):
    """SIGSTOP of the one-process run (plant, controller, trajectory) past lockstep_answer_timeout, then SIGCONT:
    the plant counted its own pause as the controller's silence and failed a run that had lost nothing (issue 10
    trial 6, N-10). Simulated time stood still with it: the run goes on and completes."""
    import time
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "4", "--processes", "one", "--set", "lockstep_answer_timeout=2")
    run.wait_for("plant: t = 1.000 s")
    run.kill_node("suite", signal.SIGSTOP)
    time.sleep(6)                                      # three times the answer timeout, well inside the DDS lease
    run.kill_node("suite", signal.SIGCONT)
    assert run.wait(240) == 0, run.stdout + run.stderr
    assert "is not responding" not in run.stderr, run.stderr
    assert "plant_node did not run for " in (run.out / "logs" / "suite.log").read_text(errors="replace")
    run.assert_nothing_left()
