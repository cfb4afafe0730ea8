"""Analysis of any bag of ours: rows of an affine_nh_core Timeseries, then the offline loop's own
figures (``affine_nh_core.plots``) and summary (``closed_loop.summarize``): one implementation.

Rows are joined as docs/architecture.md says: each ControllerStatus (status OK) is one row k; its
``state_stamp`` picks the ConstrainedState with that header stamp and the Reference with that stamp
(or the latest one before it, for free-running runs). Topics are found by message type, so any
namespace works. A missing topic is reported by name and its fields are NaN; what can still be
computed is written. Needs mcap + mcap-ros2-support, numpy, matplotlib; no rclpy.
"""

from __future__ import annotations

import bisect
import json
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from affine_nh_bag.bagfile import MIXED_KEY, BagError, BagReader
from affine_nh_bag.gaps import GAP_MIN_S, GAP_PERIODS, WALL_CLOCK_NS, GapFinder, run_origin_ns
from affine_nh_bag.repair import require_intact

STATE = 'affine_nh_msgs/msg/ConstrainedState'
REFERENCE = 'affine_nh_msgs/msg/Reference'
STATUS = 'affine_nh_msgs/msg/ControllerStatus'
CONTROL = 'affine_nh_msgs/msg/ControlInput'
BRIDGE_STATUS = 'affine_nh_msgs/msg/BridgeStatus'
STATUS_OK = 0
INACTIVE_DETAIL = 'no command until activated'   # controller_node._stop_commanding's status detail
BRIDGE_INACTIVE_DETAIL = 'inactive: '             # vehicle_bridge's bridge_status while inactive (10 Hz)


@dataclass
class BagRows:
    """What a bag yielded: the Timeseries, and what was missing or skipped (for the user)."""
    timeseries: object
    missing_topics: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    run_info: dict = field(default_factory=dict)
    duration_s: float = 0.0
    gaps: list[dict] = field(default_factory=list)   # spans with no row (gaps.GapFinder over the row stamps)
    repaired: str = ''                                # metadata.yaml's repair report (bag.sh repair dropped data)
    restarts_s: list[float] = field(default_factory=list)   # t of rows where the controller began again
    ends_early: dict | None = None    # the rows end before the run's requested duration (_ends_early)
    inactive: list[dict] = field(default_factory=list)   # spans the controller was deactivated (_inactive_spans)
    lost: dict = field(default_factory=dict)   # topic -> messages the recorder lost (metadata.yaml's affine_nh.lost)
    scenario: str | None = None           # the scenario the run was recorded as (_recorded_run), None: not known
    control_rate_hz: float | None = None  # the run's control rate as recorded (_recorded_run), None: not known
    run_duration_s: float | None = None   # the run's requested duration (_requested_duration), None: not known


def _ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def pick_topic(reader: BagReader, type_name: str) -> str | None:
    """The bag's topic of this type (an /affine_nh/ one first, then by name); None when there is none."""
    topics = sorted(t.name for t in reader.topics.values() if t.type == type_name)
    if not topics:
        return None
    preferred = [t for t in topics if t.startswith('/affine_nh/')]
    return (preferred or topics)[0]


def _vec(values) -> list[float]:
    return [float(v) for v in values]


def read_rows(path) -> BagRows:
    """Read a bag into a Timeseries (see the module docstring for the join)."""
    from affine_nh_core.closed_loop import Timeseries

    reader = BagReader(path)
    if reader.custom_data.get(MIXED_KEY):   # another node's messages may be in it: no figure, no summary
        raise BagError(f'{reader.path}: the run was stopped for mixed data ({reader.custom_data[MIXED_KEY]}); '
                       'its messages may include another node\'s, so it is not analysed: run again on a free '
                       'domain (docs/bags.md, "Mixed data")')
    require_intact(reader, path)    # a damaged chunk: what bag.sh info says (repair advice), not a ZstdError
    topics = {kind: pick_topic(reader, type_name) for kind, type_name in
              (('state', STATE), ('reference', REFERENCE), ('controller_status', STATUS),
               ('control_input', CONTROL), ('bridge_status', BRIDGE_STATUS))}
    missing = [f'{kind} ({type_name})' for (kind, type_name) in
               (('state', STATE), ('reference', REFERENCE), ('controller_status', STATUS))
               if topics[kind] is None]
    notes: list[str] = []
    wanted = [t for t in topics.values() if t is not None]
    states: dict[int, object] = {}
    references: dict[int, object] = {}
    statuses: list[object] = []
    controls: dict[int, object] = {}
    stopped_ns: list[int] = []          # controller_node said it stopped commanding (realtime)
    bridge_stopped_ns: list[int] = []   # vehicle_bridge was inactive
    control_ns: list[int] = []          # control_input header stamps (when the controller commanded)
    skipped = 0
    for topic, _, _, msg in reader.messages(topics=wanted, decode=True):
        if topic == topics['state']:
            states.setdefault(_ns(msg.header.stamp), msg)
        elif topic == topics['reference']:
            references.setdefault(_ns(msg.header.stamp), msg)
        elif topic == topics['controller_status']:
            if msg.status == STATUS_OK and len(msg.e1):
                statuses.append(msg)
            else:
                skipped += 1
                if INACTIVE_DETAIL in msg.detail:   # controller_node's last status before it stops commanding
                    stopped_ns.append(_ns(msg.header.stamp))
        elif topic == topics['control_input']:
            controls.setdefault(_ns(msg.state_stamp), msg)
            control_ns.append(_ns(msg.header.stamp))
        elif topic == topics['bridge_status'] and msg.detail.startswith(BRIDGE_INACTIVE_DETAIL):
            bridge_stopped_ns.append(_ns(msg.header.stamp))
    if skipped:
        notes.append(f'{skipped} controller_status messages with status != OK are not rows')

    # Row stamps: one per controller output; without controller_status, one per state.
    if statuses:
        seen, rows = set(), []
        for s in statuses:
            stamp = _ns(s.state_stamp) or _ns(s.header.stamp)
            if stamp not in seen:
                seen.add(stamp)
                rows.append((stamp, s))
        rows.sort(key=lambda r: r[0])
    elif states:
        rows = [(stamp, None) for stamp in sorted(states)]
    else:
        raise BagError(f'{reader.path}: neither a ConstrainedState nor a ControllerStatus topic: '
                       f'nothing to analyse (topics: {", ".join(sorted(reader.topics)) or "none"})')
    ref_stamps = sorted(references)

    def reference_at(stamp):
        if stamp in references:
            return references[stamp]
        i = bisect.bisect_right(ref_stamps, stamp) - 1
        return references[ref_stamps[i]] if i >= 0 else None

    cols: dict[str, list] = {name: [] for name in (
        't', 'q', 'q_dot', 'z', 'z_dot', 'multiplier', 'constraint_residual', 'z_d', 'q_d',
        'multiplier_d', 'e1', 'e1_dot', 'e2', 'mu', 'theta_hat', 'multiplier_error',
        'multiplier_command', 'tau', 'tau_saturated', 'adaptation_frozen')}
    no_state = no_ref = 0
    for stamp, status in rows:
        state = states.get(stamp)
        ref = reference_at(stamp)
        no_state += state is None
        no_ref += ref is None
        cols['t'].append(stamp * 1e-9)
        for name in ('q', 'q_dot', 'z', 'z_dot', 'multiplier', 'constraint_residual'):
            cols[name].append(_vec(getattr(state, name)) if state is not None else None)
        for name in ('z_d', 'q_d', 'multiplier_d'):
            cols[name].append(_vec(getattr(ref, name)) if ref is not None else None)
        if status is not None:
            for name in ('e1', 'e1_dot', 'e2', 'mu', 'multiplier_error', 'multiplier_command', 'tau'):
                cols[name].append(_vec(getattr(status, name)))
            cols['theta_hat'].append(float(status.theta_hat))
            cols['tau_saturated'].append(float(getattr(status, 'saturated', math.nan)))
            cols['adaptation_frozen'].append(float(getattr(status, 'adaptation_frozen', math.nan)))
        else:
            cols['tau_saturated'].append(math.nan)
            cols['adaptation_frozen'].append(math.nan)
            control = controls.get(stamp)
            e1 = (np.subtract(cols['z_d'][-1], cols['z'][-1]).tolist()
                  if cols['z_d'][-1] is not None and cols['z'][-1] is not None else None)
            for name in ('e1_dot', 'e2', 'mu', 'multiplier_command'):
                cols[name].append(None)
            cols['e1'].append(e1)
            lam, lam_d = cols['multiplier'][-1], cols['multiplier_d'][-1]
            cols['multiplier_error'].append(np.subtract(lam, lam_d).tolist()
                                            if lam is not None and lam_d is not None and len(lam) == len(lam_d) else None)
            cols['tau'].append(_vec(control.tau) if control is not None else None)
            cols['theta_hat'].append(math.nan)
    if topics['state'] is not None and no_state:
        notes.append(f'{no_state} of {len(rows)} rows have no state with the same stamp')
    if topics['reference'] is not None and no_ref:
        notes.append(f'{no_ref} of {len(rows)} rows have no reference at or before their stamp')

    def matrix(name: str, width_hint: int = 1) -> np.ndarray | None:
        values = cols[name]
        widths = {len(v) for v in values if v is not None}
        if not widths or widths == {0}:
            return None
        width = max(widths)
        out = np.full((len(values), width), np.nan)
        for i, v in enumerate(values):
            if v is not None and len(v) == width:
                out[i] = v
        return out

    K = len(rows)
    meta = {}
    try:
        meta = json.loads(reader.custom_data.get('affine_nh.meta', '{}'))
    except ValueError:
        pass
    if not meta and states:
        meta = {'system': next(iter(states.values())).system}
    flags = ('tau_saturated', 'adaptation_frozen')   # (K,) 0/1 per row, NaN without a status
    arrays = {name: matrix(name) for name in cols if name not in ('t', 'theta_hat') + flags}
    z_width = next((a.shape[1] for n in ('e1', 'z', 'z_d') if (a := arrays[n]) is not None), 1)
    q_width = next((a.shape[1] for n in ('q', 'q_d') if (a := arrays[n]) is not None), 1)
    m_width = next((a.shape[1] for n in ('multiplier', 'multiplier_error', 'multiplier_d')
                    if (a := arrays[n]) is not None), 1)
    r_width = arrays['tau'].shape[1] if arrays['tau'] is not None else 1
    width = {'q': q_width, 'q_d': q_width, 'z': z_width, 'z_d': z_width, 'e1': z_width,
             'e1_dot': z_width, 'tau': r_width, 'multiplier': m_width,
             'multiplier_error': m_width, 'constraint_residual': m_width}
    for name, w in width.items():
        if arrays[name] is None:
            arrays[name] = np.full((K, w), np.nan)
    t = np.array(cols['t'])
    realtime = bool(rows) and rows[0][0] > WALL_CLOCK_NS   # wall-clock stamps
    first = run_origin_ns(rows[0][0], min(states) if states else None) if rows else 0   # t = 0 (bag.sh info's too)
    if realtime:
        t = np.array([(stamp - first) * 1e-9 for stamp, _ in rows])
        notes.append('stamps are wall-clock time: t is measured from the first state (the run\'s t = 0)')
    ts = Timeseries(t=t, theta_hat=np.array(cols['theta_hat'], dtype=float),
                    meta=meta, **{k: v for k, v in arrays.items()},
                    **{name: np.array(cols[name], dtype=float) for name in flags})
    run_info = {}
    try:
        run_info = json.loads(reader.custom_data.get('affine_nh.run', '{}'))
    except ValueError:
        pass
    gaps = GapFinder()       # issue 14's rule (bag.sh info, recorder_node): rows missing for a span
    row_topic = topics['controller_status'] if statuses else topics['state']
    for stamp, _ in rows:
        gaps.add(row_topic, stamp)
    if realtime:   # and the inputs must cover the run: a topic silent from the start, or for a span, is no data
        found = gaps.as_list() + _input_gaps(rows, first, topics, states, references, control_ns, row_topic)
    else:   # simulated time: each of the row topic, state and control_input must hold every period
        found = _missing_periods([stamp for stamp, _ in rows], row_topic)
        for kind, by_stamp in (('state', states), ('control_input', controls)):
            if topics[kind] is not None and topics[kind] != row_topic:
                found += [g for g in _missing_periods(sorted(by_stamp), topics[kind])   # one entry a span
                          if not any(g['start_ns'] <= f['end_ns'] and f['start_ns'] <= g['end_ns'] for f in found)]
    judged = {row_topic} | ({topics[k] for k in ('state', 'reference', 'control_input')} if realtime else set())
    try:  # what recorder_node found while recording (same rule, by publish stamp), for the other topics
        recorded = [g for g in json.loads(reader.custom_data.get('affine_nh.gaps', '[]'))
                    if isinstance(g, dict) and g.get('topic') not in judged and 'start_ns' in g and 'end_ns' in g]
    except ValueError:
        recorded = []
    lost = {t['name']: t['lost'] for t in reader.info()['topics'] if t['lost']}
    # vehicle_bridge's own 10 Hz status silent, none of it lost: the bridge stalled (its states can come late,
    # stamped with the vehicle's clock, and fill the state's stamps; the controller had none in time)
    recorded = [dict(g, kind='bridge_status') if g['topic'] == topics['bridge_status'] and not lost.get(g['topic'])
                else g for g in recorded]
    spans = [dict(g, start_s=(g['start_ns'] - first) * 1e-9, end_s=(g['end_ns'] - first) * 1e-9,
                  seconds=(g['end_ns'] - g['start_ns']) * 1e-9)
             for g in sorted(found + recorded, key=lambda g: g['start_ns'])]
    start = first   # t = 0 (realtime: the first state)
    requested_s = _requested_duration(reader, run_info)
    ends_early = _ends_early([stamp for stamp, _ in rows], start, first, requested_s)
    # a stop after the last row (the safe stop on SIGINT at the end, the controller stopped after the bridge)
    # is no inactive span; one where the rows end, with no row after it, is why the data ends early
    last_s = (rows[-1][0] - first) * 1e-9
    row_stamps = [stamp for stamp, _ in rows]
    inactive = [dict(span, node=node) for node, stops in (('controller_node', stopped_ns), ('vehicle_bridge', bridge_stopped_ns))
                for span in _inactive_spans(row_stamps, [t for t in stops if t > row_stamps[0]], first)
                if span['end_s'] is not None or (ends_early and span['start_s'] <= last_s + GAP_MIN_S)]
    spans = _one_entry_a_span(spans, row_topic, first)
    plant = 'vehicle_bridge' if topics['bridge_status'] is not None else 'plant_node'
    for g in spans:   # a gap that overlaps a span where a managed node was inactive: that is its cause
        g['cause'] = next((f'{span["node"]} was inactive' for span in inactive if span['start_s'] <= g['end_s']
                           and (span['end_s'] is None or g['start_s'] <= span['end_s'])), None)
        if g['cause']:
            g['node'] = g['cause'].split(' ', 1)[0]
        else:
            g.update(_culprit(g, topics, plant))
    return BagRows(ts, missing, notes, run_info, (reader.end_ns - reader.start_ns) * 1e-9, spans,
                   reader.custom_data.get('affine_nh.repaired', ''), _restarts(rows, first), ends_early, inactive,
                   lost,
                   *_recorded_run(reader, run_info), requested_s)


def _input_gaps(rows: list, first_ns: int, topics: dict, states: dict, references: dict, control_ns: list[int],
                row_topic: str) -> list[dict]:
    """Realtime: spans of the run [first state, last state or row] that a topic does not cover: silent from the
    start, between two messages or at the end for longer than the gap rule allows (max(GAP_MIN_S, GAP_PERIODS
    control periods): the start-up allowance too, since the reference starts at the first state's stamp and the
    controller's first output follows it by a few deliveries). Rows that begin late count as a row gap."""
    stamps = [stamp for stamp, _ in rows]
    period = int(np.median(np.diff(np.asarray(stamps, dtype=np.int64)))) if len(stamps) > 2 else 0
    allowance = max(int(GAP_MIN_S * 1e9), int(GAP_PERIODS * max(period, 0)))
    end = max(stamps[-1], max(states) if states else 0)
    found = []
    if stamps[0] - first_ns > allowance:    # inner row gaps: GapFinder's (the caller's)
        found.append({'topic': row_topic, 'start_ns': first_ns, 'end_ns': stamps[0],
                      'seconds': (stamps[0] - first_ns) * 1e-9})
    for kind, times in (('state', sorted(states)), ('reference', sorted(references)),
                        ('control_input', sorted(control_ns))):
        if topics[kind] is None and (kind == 'state' or topics['controller_status'] is None):
            continue    # (a suite bag has a topic from its first message on: none at all, with a controller, is none sent)
        topic = topics[kind] or f'(no {kind} topic)'
        points = [first_ns] + [t for t in times if first_ns < t < end] + [end]
        for a, b in zip(points, points[1:]):
            if b - a > allowance:
                found.append({'topic': topic, 'start_ns': a, 'end_ns': b, 'seconds': (b - a) * 1e-9, 'kind': kind})
    return found


def _one_entry_a_span(spans: list[dict], row_topic: str, first_ns: int) -> list[dict]:
    """Overlapping gaps of several topics are one span of missing data, listed once: its entry is the rows'
    (else the earliest topic's), with every topic silent in it ('topics') and each one's own span kept for the
    cause ('members')."""
    merged: list[dict] = []
    for g in spans:
        if merged and g['start_ns'] <= merged[-1]['end_ns']:
            m = merged[-1]
            m['members'].append(g)
            m['end_ns'] = max(m['end_ns'], g['end_ns'])
        else:
            merged.append({'members': [g], 'start_ns': g['start_ns'], 'end_ns': g['end_ns']})
    out = []
    for m in merged:
        members = m['members']
        lead = next((g for g in members if g['topic'] == row_topic), members[0])
        entry = {k: v for k, v in lead.items() if k != 'kind'}
        entry.update(start_ns=m['start_ns'], end_ns=m['end_ns'], start_s=(m['start_ns'] - first_ns) * 1e-9,
                     end_s=(m['end_ns'] - first_ns) * 1e-9, seconds=(m['end_ns'] - m['start_ns']) * 1e-9,
                     topics=list(dict.fromkeys(g['topic'] for g in members)), members=members)
        out.append(entry)
    return out


def _culprit(gap: dict, topics: dict, plant: str) -> dict:
    """Who stopped the data of this span. A node that stops silences only its own topics (realtime: the others
    publish on; the controller answers a missing input with tau = 0): the state alone missing is the plant's,
    the reference alone trajectory_node's, the controller's output alone (its inputs there) controller_node's.
    Both inputs missing at once is the recording's loss (or every node stalled): no culprit node, unless one came
    back while the other stayed silent for longer than the gap rule's GAP_MIN_S (seen: a plant SIGSTOPped for 2 s,
    and every other topic silent for its first second). vehicle_bridge's own status silent is its state missing
    (seen: the bridge SIGSTOPped for 2 s, its states read late with their vehicle stamps, no row in that span)."""
    kinds = {g.get('kind'): g for g in gap['members'] if g.get('kind')}
    if 'state' not in kinds and 'bridge_status' in kinds:
        kinds['state'] = kinds['bridge_status']
    roots = [k for k in ('state', 'reference') if k in kinds]
    if len(roots) == 2:   # one input back while the other stays silent (beyond the gap rule): the recording works
        (a, b) = sorted(roots, key=lambda k: kinds[k]['end_ns'])
        if kinds[b]['end_ns'] - kinds[a]['end_ns'] > GAP_MIN_S * 1e9:
            roots = [b]
    if len(roots) == 1:
        root = kinds[roots[0]]
        return {'node': plant if roots[0] == 'state' else 'trajectory_node', 'missing': root['kind'],
                'missing_s': [root['start_s'], root['end_s']]}
    if not roots and 'control_input' in kinds:
        own = kinds['control_input']
        return {'node': 'controller_node', 'missing': 'control_input', 'missing_s': [own['start_s'], own['end_s']]}
    return {'node': None}


def _inactive_spans(row_stamps: list[int], stopped_ns: list[int], first_ns: int) -> list[dict]:
    """Where a managed node was deactivated (or shut down) during the run: from its status saying so (controller,
    realtime: `deactivated: tau = 0, no command until activated`; bridge: `inactive: ...`) to the next row
    (re-activated), or to the end (None)."""
    spans = []
    for stopped in sorted(set(stopped_ns)):
        if spans and spans[-1]['end_ns'] is None:
            break
        i = bisect.bisect_right(row_stamps, stopped)
        end = row_stamps[i] if i < len(row_stamps) else None
        spans.append({'start_ns': stopped, 'end_ns': end})
    return [{'start_s': round((s['start_ns'] - first_ns) * 1e-9, 6),
             'end_s': None if s['end_ns'] is None else round((s['end_ns'] - first_ns) * 1e-9, 6)} for s in spans]


def _requested_duration(reader: BagReader, run_info: dict) -> float | None:
    """The run's requested duration (s): recorder_node's run_duration (run_sim.sh sets it), else the offline
    run info's; None when the bag does not say (a bag recorded by hand: its end cannot be judged)."""
    return _positive(reader.custom_data.get('affine_nh.run_duration_s'), run_info.get('duration_s'))


def _recorded_run(reader: BagReader, run_info: dict) -> tuple[str | None, float | None]:
    """(scenario, control rate in Hz) the run was recorded with: recorder_node's run_scenario and
    run_control_rate (run_sim.sh sets them, as run_duration), else the offline run info's; None where the bag
    does not say (recorded by hand, or before bags recorded them)."""
    scenario = reader.custom_data.get('affine_nh.run_scenario') or run_info.get('scenario')
    rate = _positive(reader.custom_data.get('affine_nh.run_control_rate_hz'), run_info.get('control_rate_hz'))
    return (str(scenario) if scenario else None), rate


def _positive(*values) -> float | None:
    """The first of `values` that is a finite number > 0 (a text from custom_data, or a number), else None."""
    for value in values:
        try:
            if value is not None and math.isfinite(float(value)) and float(value) > 0:
                return float(value)
        except (TypeError, ValueError):
            pass
    return None


def _ends_early(stamps: list[int], start_ns: int, first_ns: int, requested_s: float | None) -> dict | None:
    """{'data_ends_s', 'run_duration_s'} when the rows stop before the requested duration, else None.

    The rows cover [start, last + one period). The missing tail is judged by the rule for a gap inside the
    rows: simulated time is an exact grid, and the plant runs round(duration x rate) periods (up to half a
    period less than the duration), so a missing period is lost data (as _missing_periods): 3/4 of a period
    tells the two apart; wall-clock stamps jitter, so there it is GapFinder's rule, max(GAP_MIN_S,
    GAP_PERIODS periods). t = 0 is the run's start (lock-step: 0; realtime: the first state, as the plant's
    run.duration counts from it), and data_ends_s is given in the figures' t (from `first_ns`)."""
    if requested_s is None or len(stamps) < 3:
        return None
    period = int(np.median(np.diff(np.asarray(stamps, dtype=np.int64))))
    if period <= 0:
        return None
    tolerance = 3 * period // 4 if first_ns == 0 else max(int(GAP_MIN_S * 1e9), int(GAP_PERIODS * period))
    covered = stamps[-1] + period - start_ns
    if covered >= int(round(requested_s * 1e9)) - tolerance:
        return None
    return {'data_ends_s': round((stamps[-1] + period - first_ns) * 1e-9, 6),
            'covered_s': round(covered * 1e-9, 6), 'run_duration_s': requested_s}


def _missing_periods(sorted_stamps: list[int], topic: str) -> list[dict]:
    """Simulated-time (lock-step) stamps sit on the exact grid k * Ts from t = 0: every period missing from
    it is lost data, however short the span (wall-clock stamps jitter: GapFinder's rule judges those)."""
    stamps = np.array(sorted_stamps, dtype=np.int64)
    if len(stamps) < 3:
        return []
    period = int(np.median(np.diff(stamps)))
    if period <= 0:
        return []
    starts = np.concatenate(([-period], stamps[:-1]))   # a missing first period: the run starts at t = 0
    holes = np.nonzero(stamps - starts > period + period // 2)[0]
    return [{'topic': topic, 'start_ns': int(starts[i]) + period, 'end_ns': int(stamps[i]),
             'seconds': (int(stamps[i]) - int(starts[i]) - period) * 1e-9} for i in holes]


def _restarts(rows: list, first_ns: int) -> list[float]:
    """t of each row whose command sequence number fell back: the controller began again there (it was
    re-activated or ~/reset: mu = 0 and theta_hat = theta_hat0 again), so the rows are not one run of the law."""
    found, last = [], None
    for stamp, status in rows:
        if status is None:
            continue
        if last is not None and status.sequence < last:
            found.append(round((stamp - first_ns) * 1e-9, 9))
        last = status.sequence
    return found


def _clean(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


def is_complete(rows: BagRows) -> bool:
    """The rows are the whole run (summary.json's "complete"): no gap, no early end, nothing the recorder lost,
    no restart of the controller, nothing dropped by a repair."""
    return not (rows.gaps or rows.repaired or rows.restarts_s or rows.ends_early or rows.lost)


def summary_of(rows: BagRows, scenario: str | None = None, control_rate_hz: float | None = None) -> dict:
    """summarize() of the bag's rows; rate and duration from the run info the bag carries, else
    from the configuration's rate when the stamps agree with it, else from the stamps."""
    from affine_nh_core.closed_loop import summarize
    ts = rows.timeseries
    info = rows.run_info
    scenario = scenario or info.get('scenario') or 'unknown'
    rate = info.get('control_rate_hz')
    duration = info.get('duration_s')
    if rate is None and control_rate_hz and len(ts) > 1:
        # the typical interval (median), not rows / span: a gap (a dropped chunk) must not change the rate
        measured = 1.0 / float(np.median(np.diff(np.asarray(ts.t, dtype=float))))
        if abs(measured - control_rate_hz) <= 1e-6 * control_rate_hz:
            rate = control_rate_hz
    if rate is None and len(ts) == 1:   # one stamp measures no rate: the run's recorded one (None: not known)
        rate = rows.control_rate_hz
    if duration is None and rows.run_duration_s and not rows.ends_early:   # the requested one, as simulate.sh says
        duration = rows.run_duration_s
    if rate is not None and duration is None:   # with gaps, rows / rate would leave the missing spans out
        duration = (float(ts.t[-1] - ts.t[0]) + 1.0 / float(rate)) if rows.gaps and len(ts) > 1 else len(ts) / float(rate)
    summary = {k: _clean(v) for k, v in summarize(ts, scenario, rows.duration_s, rate, duration).items()}
    # (a complete bag keeps the offline keys); a message the recorder lost is a missing row, however few
    if not is_complete(rows):
        summary['complete'] = False
        summary['gaps'] = [{'topic': g['topic'], 'start_s': g['start_s'], 'end_s': g['end_s'], 'seconds': g['seconds'],
                            **({'topics': g['topics']} if len(g.get('topics', ())) > 1 else {}),
                            **({'cause': g['cause']} if g.get('cause') else {}),
                            **({'node': g['node']} if g.get('node') else {})} for g in rows.gaps]
        summary['repaired'] = rows.repaired or None
        summary['controller_restarts_s'] = rows.restarts_s
        summary['data_ends_s'] = rows.ends_early['data_ends_s'] if rows.ends_early else None
        summary['recorder_lost'] = rows.lost or None
        for node, key in (('controller_node', 'controller_inactive_s'), ('vehicle_bridge', 'bridge_inactive_s')):
            summary[key] = [[span['start_s'], span['end_s']] for span in rows.inactive if span['node'] == node]
    return summary


def incomplete_text(rows: BagRows) -> str:
    """Why the rows are not the whole run, in one line: the controller's inactive spans first (the cause of the
    gaps they coincide with), the data's early end, the other gaps, restarts of the controller, a repair."""
    def t(value) -> str:
        return 'the end' if value is None else f't = {value:.3f} s'
    parts = [f'{span["node"]} was inactive (deactivated during the run) from {t(span["start_s"])} to {t(span["end_s"])}'
             for span in rows.inactive]
    if rows.ends_early:
        parts.append(f'data ends at t = {rows.ends_early["data_ends_s"]:.3f} s of the '
                     f'{rows.ends_early["run_duration_s"]:g} s run')
    for g in rows.gaps:   # a span a node left without data: what was missing, and who published none
        if g.get('node') and not g.get('cause'):
            start, end = g['missing_s']
            what = {'state': 'state', 'reference': 'reference', 'control_input': 'controller output (control_input)',
                    'bridge_status': 'bridge_status, nor a state in time for the controller,'}
            parts.append(f'no {what[g["missing"]]} for t = {start:.3f} to {end:.3f} s ({end - start:.3f} s): '
                         f'{g["node"]} published none (see its log)')
    spans = [f't = {g["start_s"]:.3f} to {g["end_s"]:.3f} s ({g["seconds"]:.3f} s)' for g in rows.gaps
             if not g.get('cause') and not g.get('node')]
    if spans:
        parts.append(f'no rows for {", ".join(spans)}')
    if rows.lost:
        parts.append(f'the recorder lost {sum(rows.lost.values())} messages')
    if not parts:
        parts.append('no gap in the rows')
    if rows.restarts_s:
        parts.append(f'the controller began again (re-activated or ~/reset) at {", ".join(t(v) for v in rows.restarts_s)}, '
                     'so the rows are not one run of the law')
    if rows.repaired:
        parts.append(rows.repaired)
    return '; '.join(parts)


def _check_system(bags: list, all_rows: list, system: str | None, log, guessed: bool = False) -> None:
    """BagError when the first bag was recorded from another system than the configuration's (--scenario,
    --config): its figures and summary would carry the wrong model; a later bag of another system: a warning.
    ``guessed``: neither option was given and the bag carries no configuration (the paper's was assumed)."""
    for i, (bag, rows) in enumerate(zip(bags, all_rows)):
        recorded = rows.timeseries.meta.get('system')
        if not recorded or not system or recorded == system:
            continue
        if i == 0 and guessed:   # a ROS bag of a --config run: the file is not in the bag
            example = f' (e.g. config/{rows.scenario}.yaml)' if rows.scenario else ''
            raise BagError(f'{bag}: recorded from the system {recorded} with a configuration file the bag does not '
                           f'carry: pass --config FILE{example}')
        if i == 0:
            raise BagError(f'{bag}: recorded from the system {recorded}, but the configuration (--scenario/--config) '
                           f'is {system}; leave both out to use the bag\'s own, or name a configuration of {recorded}')
        log(f'[analyze] warning: {bag} was recorded from {recorded}, the first bag from {system}: '
            'the overlaid figures compare different systems')


def _check_scenario(bag, rows: BagRows, named: str | None, config_path, scenario: str | None, log) -> None:
    """BagError when --scenario/--config (called `named`) contradicts the scenario the bag was recorded as,
    unless both are the same configuration (the run's duration aside); a bag that does not record its
    scenario: a warning that the label cannot be checked."""
    from affine_nh_core.config import load_config
    if named is None or named == rows.scenario:
        return
    if rows.scenario is None:
        log(f'[analyze] warning: {bag} does not record its scenario (recorded by hand, or before bags recorded '
            f'it): summary.json\'s "scenario": "{named}" cannot be checked against the run')
        return
    own = _recorded_configuration(rows)
    if own is not None and _same_configuration(own, load_config(config_path, scenario=scenario)):
        return
    raise BagError(f'{bag}: recorded as the scenario {rows.scenario}, but the configuration (--scenario/--config) '
                   f'is {named}; leave both out to use the bag\'s own, or name {rows.scenario}')


def _recorded_configuration(rows: BagRows):
    """The RunConfig the bag's run used, where the bag tells it: an offline bag's own configuration, or the
    built-in scenario it was recorded as; None otherwise (a ROS run of a --config file)."""
    from affine_nh_core.config import SCENARIOS, ConfigError, RunConfig, load_config
    from affine_nh_core.inputs import yaml_load
    try:
        if rows.run_info.get('config'):
            return RunConfig.from_dict(yaml_load(rows.run_info['config'])).validate()
        if rows.scenario in SCENARIOS:
            return load_config(None, scenario=rows.scenario)
    except (ConfigError, ValueError):
        pass
    return None


def _same_configuration(a, b) -> bool:
    """The same plant, controller, reference and run settings; the duration aside (the bag's data has its own)."""
    one, other = a.to_dict(), b.to_dict()
    for d in (one, other):
        d['run'].pop('duration', None)
    return one == other


def _configuration(rows: BagRows, scenario: str | None, config_path):
    """(RunConfig, model, system name) the analysis uses: --config/--scenario, else the bag's own."""
    from affine_nh_core.config import SCENARIOS, build_model, load_config
    recorded = rows.scenario
    if scenario is None and recorded and recorded not in SCENARIOS and config_path:
        # the run's configuration file named the scenario (its file name, e.g. vessel): the file is the config
        cfg = load_config(config_path)
        cfg.scenario = recorded
    else:
        builtin = recorded if recorded in SCENARIOS else None   # (a ROS bag of a --config run: its file is not here)
        cfg = load_config(config_path, scenario=scenario or builtin or (None if config_path else 'paper'))
    model = build_model(cfg)
    system = getattr(model, 'name', None)
    if scenario in SCENARIOS:   # a built-in scenario named by --scenario is its system, whatever file was read
        system = getattr(build_model(load_config(None, scenario=scenario)), 'name', system)
    return cfg, model, system


def analyze(bags: list, out_dir, labels: list[str] | None = None, scenario: str | None = None,
            config_path: str | None = None, log=print) -> dict:
    """Figures (overlaid for several bags), trajectory and summary.json (summary_2.json, ...)."""
    from affine_nh_core.config import SCENARIOS
    from affine_nh_core.outputs import write_text
    from affine_nh_core.plots import (ROBUST_STATUS_FILE, has_robust_status, plot_paper_figures,
                                      plot_robust_status, plot_trajectory)

    out_dir = Path(out_dir)
    all_rows = []
    for bag in bags:
        rows = read_rows(bag)
        for topic in rows.missing_topics:
            log(f'[analyze] {bag}: topic missing: {topic}; its quantities are left out (NaN)')
        for note in rows.notes:
            log(f'[analyze] {bag}: {note}')
        if rows.gaps or rows.repaired or rows.restarts_s or rows.ends_early:
            log(f'[analyze] warning: {bag} is incomplete: {incomplete_text(rows)}; summary.json says "complete": false')
        all_rows.append(rows)
    first_info = all_rows[0].run_info
    named = scenario or (Path(config_path).stem if config_path else None)   # what --scenario/--config call it
    given_config = config_path
    with tempfile.TemporaryDirectory() as tmp:   # (the output directory is made once every check passed)
        if config_path is None and first_info.get('config'):  # the offline run's own configuration
            config_path = Path(tmp) / 'config_from_bag.yaml'
            write_text(config_path, first_info['config'])
        cfg, model, system = _configuration(all_rows[0], scenario, config_path)
    # neither option given, nor a configuration carried by the bag: the paper's was assumed
    guessed = scenario is None and config_path is None and all_rows[0].scenario not in SCENARIOS
    _check_system(bags, all_rows, system, log, guessed)
    _check_scenario(bags[0], all_rows[0], named, given_config, scenario, log)
    try:   # once every bag has read and every check passed: a refused bag leaves no empty directory behind
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:   # /proc/x, a read-only file system: the directory named, not an exception's name
        raise BagError(f'{out_dir}: cannot create the output directory: {exc.strerror or exc}') from None
    if config_path is not None and given_config is None:
        write_text(out_dir / 'config_from_bag.yaml', first_info['config'])
    paths: dict[str, Path] = {}
    labels = labels or ([None] if len(bags) == 1 else [Path(b).name for b in bags])
    runs = []
    for label, rows in zip(labels, all_rows):
        ts = rows.timeseries
        for key, value in (('coordinate_names', list(model.coordinate_names)),
                           ('z_names', list(model.z_names)), ('input_names', list(model.input_names)),
                           ('pose_coordinates', list(getattr(model, 'pose_coordinates', None) or []))):
            ts.meta.setdefault(key, value)
        runs.append(ts)
    named = runs if len(runs) == 1 else list(zip(labels, runs))
    for path in plot_paper_figures(named, out_dir=out_dir):
        paths[Path(path).stem] = Path(path)
    if all(not np.all(np.isnan(ts.q)) for ts in runs):
        paths['trajectory'] = Path(plot_trajectory(named, out_dir / 'trajectory.png',
                                                   stream=getattr(model, 'stream', None)))
    else:
        log('[analyze] no state positions q in the bag: trajectory.png not written')
    if any(has_robust_status(ts) for ts in runs):   # ControllerStatus.saturated / adaptation_frozen
        paths['robust_status'] = plot_robust_status(named, out_dir / ROBUST_STATUS_FILE)
    summaries = []
    for i, rows in enumerate(all_rows):   # each bag's own recorded scenario labels it (the first's is checked)
        summary = summary_of(rows, rows.scenario or scenario or cfg.scenario, cfg.run.control_rate_hz)
        name = 'summary.json' if i == 0 else f'summary_{i + 1}.json'
        write_text(out_dir / name, json.dumps(summary, indent=2) + '\n')
        paths[name.removesuffix('.json')] = out_dir / name
        summaries.append(summary)
    return {'paths': paths, 'summaries': summaries, 'rows': all_rows}
