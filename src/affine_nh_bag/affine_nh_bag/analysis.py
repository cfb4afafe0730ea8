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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from affine_nh_bag.bagfile import MIXED_KEY, BagError, BagReader
from affine_nh_bag.gaps import GapFinder
from affine_nh_bag.repair import require_intact

STATE = 'affine_nh_msgs/msg/ConstrainedState'
REFERENCE = 'affine_nh_msgs/msg/Reference'
STATUS = 'affine_nh_msgs/msg/ControllerStatus'
CONTROL = 'affine_nh_msgs/msg/ControlInput'
STATUS_OK = 0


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
               ('control_input', CONTROL))}
    missing = [f'{kind} ({type_name})' for (kind, type_name) in
               (('state', STATE), ('reference', REFERENCE), ('controller_status', STATUS))
               if topics[kind] is None]
    notes: list[str] = []
    wanted = [t for t in topics.values() if t is not None]
    states: dict[int, object] = {}
    references: dict[int, object] = {}
    statuses: list[object] = []
    controls: dict[int, object] = {}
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
        elif topic == topics['control_input']:
            controls.setdefault(_ns(msg.state_stamp), msg)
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
    if rows and rows[0][0] > 100_000_000 * 1_000_000_000:  # wall-clock stamps (a realtime run)
        t = np.array([(stamp - rows[0][0]) * 1e-9 for stamp, _ in rows])
        notes.append('stamps are wall-clock time: t is measured from the first row')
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
    if rows and rows[0][0] > 100_000_000 * 1_000_000_000:
        found = gaps.as_list()
    else:   # simulated time: each of the row topic, state and control_input must hold every period
        found = _missing_periods([stamp for stamp, _ in rows], row_topic)
        for kind, by_stamp in (('state', states), ('control_input', controls)):
            if topics[kind] is not None and topics[kind] != row_topic:
                found += [g for g in _missing_periods(sorted(by_stamp), topics[kind])   # one entry a span
                          if not any(g['start_ns'] <= f['end_ns'] and f['start_ns'] <= g['end_ns'] for f in found)]
    try:  # what recorder_node found while recording (same rule, by publish stamp), for the other topics
        recorded = [g for g in json.loads(reader.custom_data.get('affine_nh.gaps', '[]'))
                    if isinstance(g, dict) and g.get('topic') != row_topic and 'start_ns' in g and 'end_ns' in g]
    except ValueError:
        recorded = []
    first = rows[0][0] if rows and rows[0][0] > 100_000_000 * 1_000_000_000 else 0   # the figures' t (see above)
    spans = [dict(g, start_s=(g['start_ns'] - first) * 1e-9, end_s=(g['end_ns'] - first) * 1e-9,
                  seconds=(g['end_ns'] - g['start_ns']) * 1e-9)
             for g in sorted(found + recorded, key=lambda g: g['start_ns'])]
    return BagRows(ts, missing, notes, run_info, (reader.end_ns - reader.start_ns) * 1e-9, spans,
                   reader.custom_data.get('affine_nh.repaired', ''), _restarts(rows, first))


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
    if rate is not None and duration is None:   # with gaps, rows / rate would leave the missing spans out
        duration = (float(ts.t[-1] - ts.t[0]) + 1.0 / float(rate)) if rows.gaps and len(ts) > 1 else len(ts) / float(rate)
    summary = {k: _clean(v) for k, v in summarize(ts, scenario, rows.duration_s, rate, duration).items()}
    if rows.gaps or rows.repaired or rows.restarts_s:   # said in the summary (a complete bag keeps the offline keys)
        summary['complete'] = False
        summary['gaps'] = [{'topic': g['topic'], 'start_s': g['start_s'], 'end_s': g['end_s'], 'seconds': g['seconds']}
                           for g in rows.gaps]
        summary['repaired'] = rows.repaired or None
        summary['controller_restarts_s'] = rows.restarts_s
    return summary


def _check_system(bags: list, all_rows: list, system: str | None, log) -> None:
    """BagError when the first bag was recorded from another system than the configuration's (--scenario,
    --config): its figures and summary would carry the wrong model; a later bag of another system: a warning."""
    for i, (bag, rows) in enumerate(zip(bags, all_rows)):
        recorded = rows.timeseries.meta.get('system')
        if not recorded or not system or recorded == system:
            continue
        if i == 0:
            raise BagError(f'{bag}: recorded from the system {recorded}, but the configuration (--scenario/--config) '
                           f'is {system}; leave both out to use the bag\'s own, or name a configuration of {recorded}')
        log(f'[analyze] warning: {bag} was recorded from {recorded}, the first bag from {system}: '
            'the overlaid figures compare different systems')


def analyze(bags: list, out_dir, labels: list[str] | None = None, scenario: str | None = None,
            config_path: str | None = None, log=print) -> dict:
    """Figures (overlaid for several bags), trajectory and summary.json (summary_2.json, ...)."""
    from affine_nh_core.config import SCENARIOS, build_model, load_config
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
        if rows.gaps or rows.repaired or rows.restarts_s:
            spans = ', '.join(f't = {g["start_s"]:.3f} to {g["end_s"]:.3f} s ({g["seconds"]:.3f} s)' for g in rows.gaps)
            restarts = ', '.join(f't = {t:.3f} s' for t in rows.restarts_s)
            log(f'[analyze] warning: {bag} is incomplete: ' + (f'no rows for {spans}' if spans else 'no gap in the rows')
                + (f'; the controller began again (re-activated or ~/reset) at {restarts}, so the rows are not one '
                   'run of the law' if restarts else '')
                + (f'; {rows.repaired}' if rows.repaired else '') + '; summary.json says "complete": false')
        all_rows.append(rows)
    try:   # once every bag has read: a refused bag leaves no empty directory behind
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:   # /proc/x, a read-only file system: the directory named, not an exception's name
        raise BagError(f'{out_dir}: cannot create the output directory: {exc.strerror or exc}') from None
    first_info = all_rows[0].run_info
    if config_path is None and first_info.get('config'):  # the offline run's own configuration
        config_path = out_dir / 'config_from_bag.yaml'
        write_text(config_path, first_info['config'])
    recorded = first_info.get('scenario')
    if scenario is None and recorded and recorded not in SCENARIOS and config_path:
        # the run's configuration file named the scenario (its file name, e.g. vessel): the file is the config
        cfg = load_config(config_path)
        cfg.scenario = recorded
    else:
        cfg = load_config(config_path, scenario=scenario or recorded or (None if config_path else 'paper'))
    model = build_model(cfg)
    system = getattr(model, 'name', None)
    if scenario in SCENARIOS:   # a built-in scenario named by --scenario is its system, whatever file was read
        system = getattr(build_model(load_config(None, scenario=scenario)), 'name', system)
    _check_system(bags, all_rows, system, log)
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
    for i, rows in enumerate(all_rows):
        summary = summary_of(rows, scenario or rows.run_info.get('scenario') or cfg.scenario,
                             cfg.run.control_rate_hz)
        name = 'summary.json' if i == 0 else f'summary_{i + 1}.json'
        write_text(out_dir / name, json.dumps(summary, indent=2) + '\n')
        paths[name.removesuffix('.json')] = out_dir / name
        summaries.append(summary)
    return {'paths': paths, 'summaries': summaries, 'rows': all_rows}
