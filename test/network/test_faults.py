"""Faults across separate network hosts (test/network/fault_scenarios.py; figures in docs/deployment.md).

Plant on host `plant`, controller and trajectory on host `ctrl` (realtime, 200 Hz, SCHED_FIFO),
joined by veth links through a bridge (scripts/hosts.sh); DDS over UDP only. Each test asserts
what a user must be able to rely on and prints its figures; every namespace and process is gone
afterwards. scripts/bench_faults.sh runs the same scenarios with longer windows and prints a table.

A restarted controller is a managed node: it commands only once activated (test_controller_sigkill_and_restart).
"""
from __future__ import annotations

import json
import math
import subprocess

import pytest

from fault_scenarios import COMMAND_TIMEOUT, SHORT, STATE_TIMEOUT, Windows, loop_scenario, recorder_scenario
from netns_hosts import REPO, netns_unavailable

pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(netns_unavailable() is not None, reason=str(netns_unavailable()))]

# peak |tau| after reconnection against the peak of the 1.5 s before the fault, same run
TAU_AFTER_1S_PARTITION_FACTOR = 3.0     # measured 0.6-1.4 (docs/deployment.md)
TAU_AFTER_5S_PARTITION_FACTOR = 12.0    # measured 2.4-7.6: the river carried the unpowered boat |e1| ~ 4 away
LONG_OUTAGE_POST = Windows(pre=SHORT.pre, post=12.0)   # a cold start or a far drift takes 4-8 s to recover


def report(name: str, figures: dict) -> None:
    print(f"{name}: " + json.dumps({k: v for k, v in figures.items() if not k.startswith("_")}, default=float))


def assert_measured(f: dict) -> None:
    """The controller host's bag holds every status and command (figures from complete data only)."""
    assert f["measure_lost"] == 0, f"the measuring recorder lost {f['measure_lost']} messages: {f}"


def assert_clean(figures: dict) -> None:
    assert figures["leftover_namespaces"] == [] and figures["leftover_processes"] == [], figures


def assert_plant_went_neutral(f: dict) -> None:
    """The plant applied zero tau after command_timeout without commands, within the outage."""
    assert f["neutral_events"] >= 1, f
    assert 0.0 <= f["time_to_neutral"] < f["outage"], f
    assert f["neutral_after_last_command"] >= COMMAND_TIMEOUT - 0.005, f   # it waited its timeout, not less


def assert_controller_went_stale_safely(f: dict) -> None:
    """Stale at the first period whose state was older than state_timeout; tau = 0 and the integrals
    held while stale; nothing non-finite ever published; control resumed after the fault."""
    assert "time_to_stale" in f and f["time_to_stale"] < f["outage"], f
    assert f["stale_age_at_first"] > STATE_TIMEOUT >= f["age_before_stale"], f
    assert f["zero_tau_while_stale"] and f["theta_hat_held"], f
    assert f["integrals_one_step_error"] < 1e-9, f      # the outage is one step of eq. (19), not many
    assert f["all_tau_finite"], f
    assert f["resumed"], f


@pytest.mark.parametrize("outage", [1.0, 5.0])
def test_partition_between_controller_and_plant(tmp_path, ros_domain, outage):
    f = loop_scenario(tmp_path, ros_domain, "partition", outage, SHORT if outage < 2 else LONG_OUTAGE_POST)
    report(f"partition {outage:g} s", f)
    assert_measured(f)
    assert_plant_went_neutral(f)
    assert_controller_went_stale_safely(f)
    assert not math.isnan(f["time_to_recover"]), f"|e1| never back below its pre-fault median: {f}"
    factor = TAU_AFTER_1S_PARTITION_FACTOR if outage < 2 else TAU_AFTER_5S_PARTITION_FACTOR
    assert f["peak_tau_after"] <= factor * f["pre_peak_tau"], f
    assert f["states_lost"] > 0 and f["commands_lost"] > 0, f       # the partition really cut the traffic
    assert_clean(f)


def test_controller_sigkill_and_restart(tmp_path, ros_domain):
    f = loop_scenario(tmp_path, ros_domain, "controller_kill", 2.0, LONG_OUTAGE_POST)
    report("controller SIGKILL + restart", f)
    assert_measured(f)
    assert_plant_went_neutral(f)
    # a new controller, counting from sequence 0 (not the old one's count); when the recorder matched it in
    # time to see its first command, that command is t = 0 of eq. (19): theta_hat0 (on a loaded machine the
    # recorder may match the restarted publisher a few hundred periods late)
    assert f["resumed"] and f["first_sequence_after"] < f["last_sequence_before"], f
    # the restarted controller is a managed node: no command before it was activated (issue 12)
    assert f["commands_before_activation"] == 0, f
    assert f["first_sequence_after"] != 0 or f["theta_hat_after"] == 1.0, f
    assert f["all_tau_finite"], f
    assert not math.isnan(f["time_to_recover"]), f
    assert_clean(f)


def test_plant_crash_and_restart(tmp_path, ros_domain):
    f = loop_scenario(tmp_path, ros_domain, "plant_kill", 2.0, LONG_OUTAGE_POST)
    report("plant SIGKILL + restart", f)
    assert_measured(f)
    assert_controller_went_stale_safely(f)
    assert not math.isnan(f["time_to_recover"]), f
    assert_clean(f)


def test_rate_limited_link_at_1khz(tmp_path, ros_domain):
    """1 Mbit/s (tc tbf) on the plant's link with the loop at 1 kHz: states and commands are
    dropped and delayed, so the controller goes stale and the plant neutral, again and again.
    What must hold: tau = 0 whenever stale, nothing non-finite, control resumes after the limit."""
    f = loop_scenario(tmp_path, ros_domain, "rate_limit", 3.0, SHORT, rate="1mbit", rate_hz=1000.0, fifo=False)
    report("1 Mbit/s at 1 kHz", f)
    assert_measured(f)
    assert f["all_tau_finite"] and f["stale_commands_nonzero"] == 0, f
    assert f["resumed"], f
    assert f["states_lost"] > 0, f      # the limit is below what the loop sends
    assert_clean(f)


def test_recorder_on_third_host_through_partition(tmp_path, ros_domain):
    f = recorder_scenario(tmp_path, ros_domain, "recorder_partition", 2.0)
    report("recorder partition 2 s", f)
    for topic in ("state", "control_input", "controller_status"):
        assert f[f"{topic}_lost_before"] == 0 and f[f"{topic}_before"] > 0, (topic, f)  # nothing before lost
        assert f[f"{topic}_lost_after"] == 0 and f[f"{topic}_after"] > 0, (topic, f)    # complete after
        gaps = [g for g in f["status_gaps"] if g["topic"] == f"/affine_nh/{topic}"]
        assert len(gaps) == 1, (topic, f["status_gaps"])                                # reported, once
        assert f["t_fault"] - 0.5 <= gaps[0]["start"] and gaps[0]["end"] <= f["t_clear"] + 1.0, (topic, gaps)
        assert f[f"{topic}_lost_in_gaps"] == f[f"{topic}_lost"] > 0, (topic, f)         # every loss inside it
    info = subprocess.run(["bash", str(REPO / "scripts" / "bag.sh"), "info", f["bags"][0]], capture_output=True,
                          text=True, timeout=120)
    assert info.returncode == 0, info.stderr
    print(info.stdout)
    assert "Gaps:" in info.stdout and "/affine_nh/state" in info.stdout.split("Gaps:")[1], info.stdout
    assert_clean(f)


def test_recorder_restart_makes_a_second_bag(tmp_path, ros_domain):
    f = recorder_scenario(tmp_path, ros_domain, "recorder_restart", 1.0)
    report("recorder restart", f)
    assert f["first_bag_unchanged"], f
    assert f["bags"][1].endswith("bag_rec_2"), f
    for topic in ("state", "control_input", "controller_status"):
        assert f[f"{topic}_lost_before"] == 0 and f[f"{topic}_lost_after"] == 0, (topic, f)
    assert_clean(f)
