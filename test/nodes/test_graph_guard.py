"""GraphGuard (affine_nh_ros.graph_guard) with real DDS discovery: a run's own node that was stopped past its
participant's lease is not foreign when it comes back; a second node under a run node's name still is.

A process stopped (SIGSTOP, or starved by realtime load) longer than its DDS lease is dropped by the others
and re-discovered when it resumes: its endpoints come back, but in the graph cache without their node name
(_NODE_NAME_UNKNOWN_, for good: its node list is not sent again). The guard called that "an endpoint without
a ROS node name" 5 s later and failed a healthy run (issue 10: a stalled recorder's lock-step run). The
stopped process here has a 2 s lease (test/helpers.py short_lease_profile) so the test need not stop it for 20 s.
"""
from __future__ import annotations

import re
import signal
import time
from pathlib import Path
from typing import Callable

import pytest
from helpers import RosProcess, short_lease_profile

pytestmark = pytest.mark.ros
PROBE = Path(__file__).with_name("graph_guard_probe.py")
RUN_NODES = "plant_node,controller_node,trajectory_node,recorder"


def _checks(guard: RosProcess) -> list[str]:
    return re.findall(r"^check: publishers (.*)$", guard.output(), re.MULTILINE)


def _wait_checks(guard: RosProcess, predicate: Callable[[str], bool], timeout: float = 120) -> int:
    """Wait for a new check (after those printed so far) whose publisher list satisfies predicate; its index."""
    start = len(_checks(guard))
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        checks = _checks(guard)
        for i in range(start, len(checks)):
            if predicate(checks[i]):
                return i
        assert guard.running, guard.describe()
        time.sleep(0.1)
    raise AssertionError(f"no such check in {timeout} s:\n{guard.describe()}")


def test_a_run_node_stopped_past_its_lease_is_not_foreign_but_a_second_one_is(tmp_path, ros_domain):
    profile = short_lease_profile(tmp_path)
    lease = {"FASTDDS_DEFAULT_PROFILES_FILE": str(profile)}
    guard = RosProcess.python(PROBE, "guard", RUN_NODES, domain_id=ros_domain, log_path=tmp_path / "guard.log")
    recorder = second = None
    try:
        recorder = RosProcess.python(PROBE, "endpoint", "recorder", domain_id=ros_domain, env=lease,
                                     log_path=tmp_path / "recorder.log")
        _wait_checks(guard, lambda c: c == "['recorder']")
        recorder._signal(signal.SIGSTOP)
        try:
            _wait_checks(guard, lambda c: c == "[]")        # its lease ended: dropped from the graph
        finally:
            recorder._signal(signal.SIGCONT)
        back = _wait_checks(guard, lambda c: c != "[]")
        assert _checks(guard)[back] == "['_NODE_NAME_UNKNOWN_']", guard.describe()   # what the guard must bear
        while len(_checks(guard)) < back + 3 * 10:          # 3 x GraphGuard.UNNAMED_CHECKS checks
            _wait_checks(guard, lambda c: True)
        assert "FOREIGN" not in guard.output(), guard.describe()

        second = RosProcess.python(PROBE, "endpoint", "recorder", domain_id=ros_domain,
                                   log_path=tmp_path / "second.log")
        guard.wait_for_output(r"FOREIGN: foreign publisher on /affine_nh/state: a second node named "
                              r"/affine_nh/recorder", timeout=120)
    finally:
        for process in (second, recorder, guard):
            if process is not None:
                process.stop()
