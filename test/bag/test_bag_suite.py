"""The node suite recorded for real: a lock-step paper run (shortened) through plant, controller and
trajectory processes, recorded by recorder_node; then the bag is read by independent readers,
analysed (== the offline loop's summary), and replayed into a fresh controller (tau bit for bit).
Publishing-side counts come from the nodes' own processes (count_publish.py wraps Publisher.publish).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bag_helpers import REPO, metadata, read_with_mcap, read_with_rosbags, start_recorder

pytestmark = pytest.mark.ros
COUNTER = Path(__file__).resolve().parent / 'count_publish.py'
DURATION = '3.0'
SUITE_TOPICS = ['/affine_nh/state', '/affine_nh/reference', '/affine_nh/control_input',
                '/affine_nh/controller_status', '/affine_nh/pose', '/affine_nh/odom',
                '/affine_nh/desired_path', '/clock']


def _counts(proc) -> dict[str, int]:
    return {m.group(1): int(m.group(2)) for m in re.finditer(r'^published-count (\S+) (\d+)$', proc.output(), re.M)}


def _stamp(t) -> int:
    return t.sec * 1_000_000_000 + t.nanosec


@pytest.fixture(scope='module')
def lockstep_bag(tmp_path_factory, request):
    """Record a lock-step run once for the tests of this module; returns (bag, published counts)."""
    import os

    from helpers import RosProcess, acquire_domain

    domain, fd = acquire_domain()
    tmp = tmp_path_factory.mktemp('suite')
    procs = []

    def start(*argv, name):
        proc = RosProcess([*argv], domain_id=domain, log_path=tmp / f'{name}.log', name=name)
        procs.append(proc)
        return proc

    params = ['--ros-args', '-p', 'mode:=lockstep', '-p', f'run.duration:={DURATION}']
    try:
        from helpers import executable_path
        rec = start(executable_path('affine_nh_bag_nodes', 'recorder_node'), '--ros-args', '-p',
                    f'output:={tmp / "bag"}', '-p', 'suite:=true', name='recorder')
        rec.wait_for_output('recording to', 30)
        ctrl = start(sys.executable, COUNTER, 'affine_nh_controller', 'controller_node', *params, name='controller')
        traj = start(sys.executable, COUNTER, 'affine_nh_controller', 'trajectory_node', *params, name='trajectory')
        # controller_node is a managed node: configure, then activate it (as run_sim.sh does)
        lifecycle = start(sys.executable, '-m', 'affine_nh_ros.lifecycle', '--timeout', '60',
                          '/affine_nh/controller_node', 'configure', 'activate', name='lifecycle')
        assert lifecycle.wait(timeout=90) == 0, lifecycle.describe()
        for topic in ('control_input', 'controller_status', 'reference'):
            rec.wait_for_output(rf'matched /affine_nh/{topic}: 1', 60)
        plant = start(sys.executable, COUNTER, 'affine_nh_sim', 'plant_node', *params, '-p', 'wait_for_recorder:=true',
                      name='plant')
        assert plant.wait(timeout=240) == 0, plant.describe()
        ctrl.stop()
        traj.stop()
        time.sleep(0.5)
        assert rec.stop() == 0, rec.describe()
        published = {}
        for proc in (plant, ctrl, traj):
            published.update(_counts(proc))
        yield tmp / 'bag', published, tmp
    except BaseException:
        for proc in procs:
            print(proc.describe())
        raise
    finally:
        for proc in reversed(procs):
            try:
                proc.stop()
            except Exception:
                pass
        os.close(fd)


def test_recorded_lockstep_run_read_by_rosbags_and_mcap(lockstep_bag):
    bag, published, _ = lockstep_bag
    print('published on the nodes\' side:', published)
    steps = int(round(float(DURATION) * 1000))
    assert published['/affine_nh/control_input'] >= steps
    meta = metadata(bag)
    counts = {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']}
    assert json.loads(meta['custom_data']['affine_nh.lost']).get('/affine_nh/state') == 0
    by_rosbags = read_with_rosbags(bag)
    by_mcap = read_with_mcap(bag / 'bag_0.mcap')
    for topic in SUITE_TOPICS:
        assert counts[topic] == published[topic], (topic, counts[topic], published[topic])
        assert len(by_rosbags[topic]) == published[topic], topic
        assert len(by_mcap[topic]) == published[topic], topic
        log_times = [m[0] for m in by_mcap[topic]]
        assert log_times == sorted(log_times), topic
    for topic in ('/affine_nh/state', '/affine_nh/control_input', '/affine_nh/controller_status', '/clock'):
        msgs = [m[2] for m in by_mcap[topic]]
        stamps = [_stamp(m.clock if topic == '/clock' else m.header.stamp) for m in msgs]
        assert stamps == sorted(stamps), f'{topic}: stamps not monotonic'
    states = [_stamp(m[2].header.stamp) for m in by_mcap['/affine_nh/state']]
    assert states[0] == 0 and sorted(set(states))[:3] == [0, 1_000_000, 2_000_000]  # from t = 0 on
    assert meta['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles'][0]['reliability'] == 'reliable'


def test_analysis_of_ros_lockstep_bag_equals_offline_run(lockstep_bag, tmp_path):
    bag, _, _ = lockstep_bag
    offline = tmp_path / 'offline'
    run = subprocess.run([str(REPO / 'scripts' / 'simulate.sh'), '--duration', DURATION, '--out', str(offline),
                          '--quiet'], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    out = tmp_path / 'analysis'
    result = subprocess.run([str(REPO / 'scripts' / 'analyze.sh'), str(bag), '--out', str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    a = json.loads((out / 'summary.json').read_text())
    b = json.loads((offline / 'summary.json').read_text())
    assert set(a) == set(b)
    for key, value in b.items():
        if key == 'wall_time_s':
            continue
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            assert a[key] == pytest.approx(value, abs=1e-9, rel=0), key
        elif isinstance(value, list):
            assert a[key] == pytest.approx(value, abs=1e-9, rel=0), key
        else:
            assert a[key] == value, key
    print('ROS lock-step bag vs offline summary: max |difference| =',
          max(abs(a[k] - b[k]) for k in b if isinstance(b[k], float) and k != 'wall_time_s'))


def test_replay_into_fresh_controller_reproduces_tau(lockstep_bag, ros_domain):
    bag, _, _ = lockstep_bag
    result = subprocess.run([str(REPO / 'scripts' / 'replay.sh'), str(bag), '--controller'],
                            capture_output=True, text=True, timeout=300)
    print(result.stdout, result.stderr[-2000:])
    assert result.returncode == 0, result.stderr
    assert f'{int(round(float(DURATION) * 1000))} lock-step periods replayed' in result.stdout
    assert 'max |tau_replayed - tau_recorded| = 0.000e+00, 0 periods differ' in result.stdout
    changed = subprocess.run([str(REPO / 'scripts' / 'replay.sh'), str(bag), '--controller', '--set',
                              'controller.ks=2.0'], capture_output=True, text=True, timeout=300)
    assert changed.returncode == 1 and 'first difference at period' in changed.stdout  # a real check
    # said on stderr too: it was on stdout only, so a failure looked like no message (issue 10 trial 7, T-15)
    assert 'replay.sh --controller: the fresh controller does not reproduce the recorded tau: ' in changed.stderr, \
        changed.stderr
