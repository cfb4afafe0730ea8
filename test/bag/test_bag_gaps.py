"""Gaps (affine_nh_bag.gaps): the one rule used by recorder_node and bag.sh info, on synthetic
stamps and on a bag; recorder_node's if_exists:=new never reuses an existing bag directory."""
from __future__ import annotations

import subprocess

import pytest

from affine_nh_bag.gaps import GapFinder, format_gaps

MS = 1_000_000
T0 = 1_800_000_000 * 1_000_000_000          # a wall-clock stamp (2027)


def test_gap_is_a_silence_longer_than_the_minimum_and_ten_intervals():
    finder = GapFinder(min_gap_s=0.5)
    stamps = [T0 + k * MS for k in range(1000)] + [T0 + (2000 + k) * MS for k in range(100)]  # 1 kHz, 1.001 s hole
    found = [g for s in stamps if (g := finder.add("/a", s)) is not None]
    assert found == [(T0 + 999 * MS, T0 + 2000 * MS)]
    # 1 Hz topic: a 3 s silence is 3 intervals, not a gap; 14 s is
    for s in [T0 + k * 1000 * MS for k in list(range(12)) + [14, 28]]:
        finder.add("/slow", s)
    assert finder.gaps["/slow"] == [(T0 + 14000 * MS, T0 + 28000 * MS)]
    # two 1 Hz publishers 5 ms apart on one topic: intervals of 5 ms and 995 ms, no gap
    for k in range(30):
        assert finder.add("/two", T0 + k * 1000 * MS) is None and finder.add("/two", T0 + (k * 1000 + 5) * MS) is None
    # fewer than MIN_MESSAGES messages: nothing to judge by
    assert finder.add("/c", T0) is None and finder.add("/c", T0 + MS) is None and finder.add("/c", T0 + 9000 * MS) is None
    # a jitter of 0.3 s at 1 kHz is below the 0.5 s minimum; a repeated or older stamp is ignored
    for s in [T0 + k * MS for k in range(10)] + [T0 + 309 * MS, T0 + 309 * MS, T0 + 5 * MS]:
        assert finder.add("/b", s) is None
    rows = finder.as_list()
    assert [r["topic"] for r in rows] == ["/a", "/slow"] and rows[0]["seconds"] == pytest.approx(1.001)
    assert "/two" not in finder.gaps and "/c" not in finder.gaps
    text = format_gaps(rows, T0)
    assert "/a" in text and "1.001 s missing" in text and "UTC" in text and "t = 0.999 to 2.000 s" in text
    assert format_gaps([], T0).startswith("Gaps:         none")
    with pytest.raises(ValueError, match="gap_min"):
        GapFinder(0.0)


def test_bag_info_reports_the_missing_span(tmp_path):
    from affine_nh_bag.bagfile import BagWriter
    from affine_nh_msgs.msg import ControlInput
    from rclpy.serialization import serialize_message

    writer = BagWriter(tmp_path / "bag")
    channel = writer.add_topic("/affine_nh/control_input", "affine_nh_msgs/msg/ControlInput")
    msg = ControlInput()
    for k in list(range(200)) + list(range(1200, 1400)):   # 200 Hz (5 ms), 5 s missing after 1 s
        stamp = T0 + k * 5 * MS
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        writer.write(channel, serialize_message(msg), stamp, stamp)
    writer.close()
    result = subprocess.run(["bash", "scripts/bag.sh", "info", str(tmp_path / "bag")], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    gaps = result.stdout.split("Gaps:")[1]
    assert "/affine_nh/control_input" in gaps and "5.005 s missing" in gaps and "t = 0.995 to 6.000 s" in gaps, \
        result.stdout


def test_bag_info_times_a_runs_gaps_from_its_first_state_as_the_analysis_does(tmp_path):
    """Trial 6, N-33: bag.sh info timed a MAVLink run's gap from the bag's first message (bridge_status, before the
    bridge's first state), run_sim.sh from the first state: t = 6.543 vs 2.118 s for one gap. Both use t = 0 at the
    run's first state now, and info says so."""
    import json

    from affine_nh_bag.analysis import read_rows
    from affine_nh_bag.bagfile import BagWriter
    from affine_nh_msgs.msg import BridgeStatus, ConstrainedState
    from rclpy.serialization import serialize_message

    writer = BagWriter(tmp_path / "bag")
    status_ch = writer.add_topic("/affine_nh/bridge_status", "affine_nh_msgs/msg/BridgeStatus")
    state_ch = writer.add_topic("/affine_nh/state", "affine_nh_msgs/msg/ConstrainedState")
    recorder = GapFinder()
    status, state = BridgeStatus(link_up=True, detail="active"), ConstrainedState(system="boat_on_river")
    for k in range(6000):              # 1 ms steps: bridge_status at 10 Hz from 0 s, silent 3 to 4 s; state from 2 s
        stamp = T0 + k * MS
        if k % 100 == 0 and not 3000 <= k < 4000:
            status.header.stamp.sec, status.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            writer.write(status_ch, serialize_message(status), stamp, stamp)
            recorder.add("/affine_nh/bridge_status", stamp)
        if k >= 2000:
            state.header.stamp.sec, state.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            state.q, state.q_dot, state.z, state.z_dot = [0.0] * 3, [0.0] * 3, [0.0] * 2, [0.0] * 2
            state.multiplier, state.constraint_residual = [0.0], [0.0]
            writer.write(state_ch, serialize_message(state), stamp, stamp)
    writer.close({"affine_nh.gaps": json.dumps(recorder.as_list())})
    result = subprocess.run(["bash", "scripts/bag.sh", "info", str(tmp_path / "bag")], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    gaps = result.stdout.split("Gaps:")[1]
    assert "t from the run's first state" in gaps and "/affine_nh/bridge_status" in gaps, result.stdout
    assert "t = 0.900 to 2.000 s" in gaps, result.stdout        # 2.9 to 4.0 s after the bag's first message
    [gap] = read_rows(tmp_path / "bag").gaps
    assert (round(gap["start_s"], 3), round(gap["end_s"], 3)) == (0.9, 2.0) and gap["node"] == "vehicle_bridge", gap


def test_recorder_if_exists_new_picks_a_free_name(tmp_path):
    from affine_nh_bag_nodes.recorder_node import free_output

    out = str(tmp_path / "bag")
    assert free_output(out, "new") == out
    (tmp_path / "bag").mkdir()
    assert free_output(out, "fail") == out               # BagWriter then refuses it, naming it
    assert free_output(out, "new") == out + "_2"
    (tmp_path / "bag_2").mkdir()
    assert free_output(out, "new") == out + "_3"
    with pytest.raises(ValueError, match="if_exists"):
        free_output(out, "overwrite")
