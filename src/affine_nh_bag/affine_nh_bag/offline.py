"""Write an offline run (an affine_nh_core Timeseries) as a bag of the same format the recorder writes.

Row k becomes, at stamp t_k, one ConstrainedState (state), Reference (reference), ControlInput
(control_input) and ControllerStatus (controller_status) on the suite's topics, encoded with
mcap-ros2-support's CDR encoder against the same definition text the recorder stores. No rclpy:
this is what ``scripts/simulate.sh --bag`` uses. Times: log_time = publish_time = header.stamp = t_k.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from mcap_ros2._dynamic import serialize_dynamic

from affine_nh_bag import definitions
from affine_nh_bag.bagfile import BagWriter, qos_profile

NAMESPACE = '/affine_nh'
TOPICS = {  # topic suffix: message type (docs/architecture.md, ROS graph)
    'state': 'affine_nh_msgs/msg/ConstrainedState',
    'reference': 'affine_nh_msgs/msg/Reference',
    'control_input': 'affine_nh_msgs/msg/ControlInput',
    'controller_status': 'affine_nh_msgs/msg/ControllerStatus',
}



def _flag(values, k: int) -> bool:
    """Row k of an optional 0/1 field of the Timeseries (False when the run has none)."""
    return bool(values is not None and values[k] > 0.5)

def _encoder(type_name: str):
    return serialize_dynamic(type_name, definitions.full_definition(type_name))[type_name]


def _stamp(ns: int) -> dict:
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return {'sec': sec, 'nanosec': nanosec}


def _row(array, k) -> list:
    return [] if array is None else [float(v) for v in np.atleast_1d(array[k])]


def write_timeseries_bag(ts, path: str | os.PathLike, frame_id: str = 'world',
                         namespace: str = NAMESPACE, run_info: dict | None = None,
                         reference=None) -> Path:
    """Write `ts` as a bag directory at `path` (must not exist); returns the bag path.

    With `reference` (the run's affine_nh_core reference object), each Reference message carries
    the full sample at t_k (z_d and its derivatives), so the bag can drive a controller (replay).

    `run_info` (e.g. scenario, control_rate_hz, duration_s, config YAML) goes into custom_data
    as JSON under ``affine_nh.run`` so that analysis reproduces the offline summary.
    """
    # chunks by size only (no wall-clock flush: nothing is live here), so the same run gives the same chunks
    writer = BagWriter(path, max_chunk_interval_s=None)
    qos = [qos_profile('keep_last', 10, 'reliable', 'volatile')]
    channels = {suffix: writer.add_topic(f'{namespace}/{suffix}', type_name, qos)
                for suffix, type_name in TOPICS.items()}
    enc = {suffix: _encoder(type_name) for suffix, type_name in TOPICS.items()}
    system = str(ts.meta.get('system', ''))
    stamps = np.rint(np.asarray(ts.t, dtype=float) * 1e9).astype(np.int64)
    try:
        for k in range(len(ts)):
            ns = int(stamps[k])
            header = {'stamp': _stamp(ns), 'frame_id': frame_id}
            tau = _row(ts.tau, k)
            state = {'header': header, 'system': system, 'q': _row(ts.q, k), 'q_dot': _row(ts.q_dot, k),
                     'z': _row(ts.z, k), 'z_dot': _row(ts.z_dot, k), 'multiplier': _row(ts.multiplier, k),
                     'constraint_residual': _row(ts.constraint_residual, k),
                     'multiplier_is_estimate': False}
            derivatives = {'z_d_dot': [], 'z_d_ddot': [], 'z_d_dddot': []}
            if reference is not None:
                sample = reference.sample(float(ts.t[k]))
                derivatives = {name: [float(v) for v in np.atleast_1d(getattr(sample, name))]
                               for name in derivatives}
            reference_msg = {'header': header, 'z_d': _row(ts.z_d, k), **derivatives,
                             'multiplier_d': _row(ts.multiplier_d, k), 'q_d': _row(ts.q_d, k)}
            control = {'header': header, 'tau': tau, 'state_stamp': _stamp(ns), 'sequence': k}
            status = {'header': header, 'state_stamp': _stamp(ns), 'sequence': k, 'e1': _row(ts.e1, k),
                      'e1_dot': _row(ts.e1_dot, k), 'e2': _row(ts.e2, k), 'mu': _row(ts.mu, k),
                      'theta_hat': float(ts.theta_hat[k]), 'multiplier_error': _row(ts.multiplier_error, k),
                      'multiplier_command': _row(ts.multiplier_command, k), 'tau': tau,
                      'compute_time': 0.0, 'state_age': 0.0, 'reference_age': 0.0, 'status': 0,
                      'detail': '', 'saturated': _flag(ts.tau_saturated, k),
                      'adaptation_frozen': _flag(ts.adaptation_frozen, k)}
            for suffix, msg in (('state', state), ('reference', reference_msg),
                                ('controller_status', status), ('control_input', control)):
                writer.write(channels[suffix], enc[suffix](msg), ns, ns, sequence=k)
    except OSError:  # disk full: a bag that cannot be finished is removed (the run can write it again)
        writer.discard()
        raise
    except BaseException:
        writer.close({'affine_nh.writer': 'affine_nh_bag offline (interrupted)'})
        raise
    custom = {'affine_nh.writer': 'affine_nh_bag offline (simulate.sh --bag)',
              'affine_nh.lost': json.dumps({}),
              'affine_nh.meta': json.dumps({k: v for k, v in ts.meta.items() if k != 'model'}, default=str)}
    if run_info:
        custom['affine_nh.run'] = json.dumps(run_info, default=str)
    try:
        writer.close(custom)
    except OSError:
        writer.discard()
        raise
    return Path(path)
