"""What a realtime bag with missing input says (issue 10 trial 3, items 24, 25, 46): a run whose rows lack a
reference or a control is never complete, and the span is named once, with the node that published nothing.

The bags are written here as recorder_node writes a suite run (a topic appears with its first message):
1 kHz wall-clock states, references and controller outputs, with one node silent for a span.
"""
from __future__ import annotations

import json

import pytest

T0 = 1_800_000_000 * 10**9      # wall-clock stamps (a realtime run)
MS = 1_000_000
RUN_S = 6


def _write(path, silent: dict[str, tuple[float, float]], statuses_ok: bool = True, lost: dict | None = None,
           bridge: bool = False) -> None:
    """A 6 s realtime bag; `silent` maps 'state' / 'reference' / 'controller' / 'all' to a span (s) with no
    message of it. A controller without its input publishes what controller_node does: tau = 0 and a stale
    status (a reference never received: 'no reference received yet' at 10 Hz and no control_input).
    bridge: a MAVLink run's, with vehicle_bridge's 10 Hz bridge_status (silent in 'bridge') and its gaps in
    affine_nh.gaps as recorder_node finds them; 'stale' is a span where the controller had no fresh state."""
    from affine_nh_bag.bagfile import BagWriter
    from affine_nh_bag.gaps import GapFinder
    from affine_nh_msgs.msg import BridgeStatus, ConstrainedState, ControlInput, ControllerStatus, Reference
    from rclpy.serialization import serialize_message

    writer = BagWriter(path)
    channels = {}
    recorder_gaps = GapFinder()

    def write(topic, type_name, msg, t_ns):
        if topic not in channels:
            channels[topic] = writer.add_topic(topic, type_name)
        writer.write(channels[topic], serialize_message(msg), t_ns, t_ns)

    def off(kind, t):
        for key in (kind, 'all'):
            if key in silent and silent[key][0] <= t < silent[key][1]:
                return True
        return False

    for k in range(RUN_S * 1000):
        t, stamp = k / 1000, T0 + k * MS
        sec, nsec = divmod(stamp, 10**9)
        has_state, has_ref = not off('state', t), not off('reference', t)
        if bridge and k % 100 == 0 and not off('bridge', t):
            status = BridgeStatus(link_up=True, detail='active')
            status.header.stamp.sec, status.header.stamp.nanosec = sec, nsec
            write('/affine_nh/bridge_status', 'affine_nh_msgs/msg/BridgeStatus', status, stamp)
            recorder_gaps.add('/affine_nh/bridge_status', stamp)
        if has_state:
            state = ConstrainedState(system='boat_on_river', q=[0.1 * t, 0.0, 0.0], q_dot=[0.1, 0.0, 0.0],
                                     z=[0.1 * t, 0.0], z_dot=[0.1, 0.0], multiplier=[0.0], constraint_residual=[0.0])
            state.header.stamp.sec, state.header.stamp.nanosec = sec, nsec
            write('/affine_nh/state', 'affine_nh_msgs/msg/ConstrainedState', state, stamp)
        if has_ref:
            ref = Reference(z_d=[0.1 * t, 0.0], z_d_dot=[0.1, 0.0], z_d_ddot=[0.0, 0.0], z_d_dddot=[0.0, 0.0],
                            multiplier_d=[0.0], q_d=[0.1 * t, 0.0, 0.0])
            ref.header.stamp.sec, ref.header.stamp.nanosec = sec, nsec
            write('/affine_nh/reference', 'affine_nh_msgs/msg/Reference', ref, stamp)
        if off('controller', t) or off('all', t):
            continue
        status = ControllerStatus()
        status.header.stamp.sec, status.header.stamp.nanosec = sec, nsec
        status.state_stamp.sec, status.state_stamp.nanosec = sec, nsec
        if 'reference' in silent and silent['reference'] == (0, RUN_S):   # never a reference: waiting, no command
            if k % 100 == 0:
                status.status, status.detail = ControllerStatus.STATUS_WAITING, 'no reference received yet'
                write('/affine_nh/controller_status', 'affine_nh_msgs/msg/ControllerStatus', status, stamp)
            continue
        control = ControlInput(tau=[0.0, 0.0], sequence=k)
        control.header.stamp.sec, control.header.stamp.nanosec = sec, nsec
        control.state_stamp = status.state_stamp
        write('/affine_nh/control_input', 'affine_nh_msgs/msg/ControlInput', control, stamp)
        if has_state and has_ref and statuses_ok and not off('stale', t):
            status.status, status.sequence, status.theta_hat = ControllerStatus.STATUS_OK, k, 1.0
            status.e1, status.e1_dot, status.e2, status.mu = [0.01, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
            status.multiplier_error, status.multiplier_command, status.tau = [0.0], [0.0], [0.0, 0.0]
        else:
            status.status = ControllerStatus.STATUS_STALE_STATE if not has_state else ControllerStatus.STATUS_STALE_REFERENCE
            status.detail = 'input is old'
        write('/affine_nh/controller_status', 'affine_nh_msgs/msg/ControllerStatus', status, stamp)
    writer.close({'affine_nh.run_duration_s': str(RUN_S), **({'affine_nh.lost': json.dumps(lost)} if lost else {}),
                  **({'affine_nh.gaps': json.dumps(recorder_gaps.as_list())} if bridge else {})})


def _analyse(tmp_path, silent):
    from affine_nh_bag.analysis import incomplete_text, read_rows, summary_of
    bag = tmp_path / 'bag'
    _write(bag, silent)
    rows = read_rows(bag)
    return rows, summary_of(rows, 'paper', 1000.0), incomplete_text(rows)


def test_a_complete_realtime_bag_stays_complete(tmp_path):
    rows, summary, _ = _analyse(tmp_path, {})
    assert not rows.gaps and 'complete' not in summary, rows.gaps


def test_messages_the_recorder_lost_make_the_run_incomplete_without_any_gap(tmp_path):
    """A realtime recorder under load lost a few messages here and there (no span over the gap rule's 0.5 s):
    the run said "run complete" on rows with holes. The recorder's own count is a missing row, however few."""
    from affine_nh_bag.analysis import incomplete_text, read_rows, summary_of
    _write(tmp_path / 'bag', {}, lost={'/affine_nh/state': 3, '/affine_nh/reference': 0})
    rows = read_rows(tmp_path / 'bag')
    summary = summary_of(rows, 'paper', 1000.0)
    assert not rows.gaps and summary['complete'] is False and summary['recorder_lost'] == {'/affine_nh/state': 3}
    assert incomplete_text(rows) == 'the recorder lost 3 messages', incomplete_text(rows)


def test_a_run_without_any_reference_is_incomplete_naming_trajectory_node(tmp_path):
    """Item 24: trajectory_node published nothing: the controller only waited (no control_input, no OK status);
    the summary was all null with no "complete": false, and run_sim.sh said "run complete"."""
    rows, summary, text = _analyse(tmp_path, {'reference': (0, RUN_S)})
    assert summary['complete'] is False, summary
    assert text.startswith('no reference for t = 0.000 to 5.999 s') and \
        'trajectory_node published none (see its log)' in text, text
    assert len(summary['gaps']) == 1 and summary['gaps'][0]['node'] == 'trajectory_node', summary['gaps']


@pytest.mark.parametrize('kind, node, what', [('reference', 'trajectory_node', 'no reference'),
                                              ('state', 'plant_node', 'no state'),
                                              ('controller', 'controller_node', 'no controller output (control_input)')])
def test_a_node_silent_mid_run_is_named_and_the_span_listed_once(tmp_path, kind, node, what):
    """Items 25, 46: a node stopped for 2 s mid-run: the span is listed once (it was listed once per topic,
    4 times) and blamed on the node whose topic stopped, not on the recording."""
    rows, summary, text = _analyse(tmp_path, {kind: (2.0, 4.0)})
    assert summary['complete'] is False, summary
    assert text.count(' to ') == 1, text
    assert text.startswith(f'{what} for t = 1.999 to 4.000 s') and f'{node} published none (see its log)' in text, text
    assert [g['node'] for g in summary['gaps']] == [node], summary['gaps']


def test_every_topic_silent_at_once_is_the_recordings_loss(tmp_path):
    """All topics stop together (a stalled recorder): no node is blamed; the rows' gap is listed once."""
    rows, summary, text = _analyse(tmp_path, {'all': (2.0, 4.0)})
    assert text.startswith('no rows for t = 1.999 to 4.000 s') and text.count(' to ') == 1, text
    assert 'node' not in summary['gaps'][0], summary['gaps']
    json.dumps(summary)


def test_the_input_that_stays_silent_after_the_others_came_back_is_the_culprit(tmp_path):
    """Seen in a realtime run: plant_node SIGSTOPped for 2 s, and every other topic silent for the first second of
    it too: the others came back, so the recording worked, and the state's publisher is named."""
    from affine_nh_bag.analysis import incomplete_text, read_rows
    bag = tmp_path / 'bag'
    _write(bag, {'all': (2.0, 3.0), 'state': (2.0, 4.0)})
    rows = read_rows(bag)
    text = incomplete_text(rows)
    assert text.startswith('no state for t = 1.999 to 4.000 s') and 'plant_node published none' in text, text
    assert text.count(' to ') == 1, text


def _bridge_run(tmp_path, silent, lost=None):
    from affine_nh_bag.analysis import incomplete_text, read_rows, summary_of
    _write(tmp_path / 'bag', silent, lost=lost, bridge=True)
    rows = read_rows(tmp_path / 'bag')
    return summary_of(rows, 'vessel', 1000.0), incomplete_text(rows)


def test_a_stalled_vehicle_bridge_is_named_though_its_late_states_fill_the_state_stamps(tmp_path):
    """Trial 6, N-33: vehicle_bridge SIGSTOPped for 2 s; after SIGCONT it published the telemetry read late with
    the vehicle's stamps, so the state shows no gap, but the controller had none in time (no rows) and the bridge's
    own status was silent. The recorder lost nothing: the bridge is named (run_sim.sh then points at its log),
    not "no rows" (which pointed at recorder_node.log)."""
    summary, text = _bridge_run(tmp_path, {'stale': (2.0, 4.0), 'bridge': (2.0, 4.0)})
    assert summary['complete'] is False and [g['node'] for g in summary['gaps']] == ['vehicle_bridge'], summary['gaps']
    assert text.startswith('no bridge_status, nor a state in time for the controller, for t = 1.900 to 4.000 s') \
        and 'vehicle_bridge published none (see its log)' in text and text.count(' to ') == 1, text
    assert 'no rows' not in text, text


def test_a_silent_bridge_status_the_recorder_lost_names_no_node(tmp_path):
    """The same silence with bridge_status messages the recorder counted as lost: the recording's loss, no node."""
    summary, text = _bridge_run(tmp_path, {'stale': (2.0, 4.0), 'bridge': (2.0, 4.0)},
                                lost={'/affine_nh/bridge_status': 20})
    assert 'node' not in summary['gaps'][0] and text.startswith('no rows for t = 1.900 to 4.000 s'), text
    assert 'the recorder lost 20 messages' in text, text


def test_every_topic_of_a_mavlink_run_silent_at_once_names_no_node(tmp_path):
    """The bridge's status silent with every other topic (a stalled recording, or every node): no node named."""
    summary, text = _bridge_run(tmp_path, {'all': (2.0, 4.0)})
    assert 'node' not in summary['gaps'][0] and text.startswith('no rows for t = 1.900 to 4.000 s'), text
