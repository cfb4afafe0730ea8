"""scripts/bench_bag.sh --short runs end to end and prints its figures (no speed is asserted)."""

import re
import subprocess

import pytest

from bag_helpers import REPO

pytestmark = pytest.mark.ros


def test_bench_bag_short_prints_figures(ros_domain, tmp_path):
    result = subprocess.run([str(REPO / 'scripts' / 'bench_bag.sh'), '--short', '--work', str(tmp_path)], capture_output=True, text=True,
                            timeout=600)
    print(result.stdout)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert re.search(r'ours: 2000/2000 recorded, lost 0, [\d,]+ msgs/s', result.stdout)
    assert re.search(r'baseline: 2000/2000 recorded, lost 0, [\d,]+ msgs/s', result.stdout)
    assert re.search(r'ratio recorder_node / baseline = [\d.]+x', result.stdout)
    assert re.search(r'paper run \(2 s simulated.*lost 0: [\d.]+ KiB per simulated s', result.stdout)


def _user_env(marker=None):
    """The user's environment: no ROS_DOMAIN_ID (bench_bag.sh then uses its own default)."""
    import os
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    if marker:
        env['AFFINE_NH_TEST_MARKER'] = marker
    return env


@pytest.mark.parametrize('args, says', [
    (['--messages', '0'], '--messages must be an integer >= 1, got 0'),     # was silently the default 20000
    (['--messages', '-5', '--short'], '--messages must be an integer >= 1, got -5'),
    (['--messages', '1.5'], "argument --messages: invalid int value: '1.5'"),
    (['--publish', '0'], '--publish must be an integer >= 1, got 0'),     # the helper: was the whole benchmark
])
def test_bench_bag_refuses_a_bad_option_up_front(tmp_path, args, says):
    """Issue 10, trial 3 item 47: exit 2 naming the option before anything starts; no ROS_DOMAIN_ID set."""
    work = tmp_path / 'work'
    result = subprocess.run([str(REPO / 'scripts' / 'bench_bag.sh'), *args, '--work', str(work)],
                            capture_output=True, text=True, timeout=120, env=_user_env())
    assert result.returncode == 2, result.stdout + result.stderr
    assert says in result.stderr and 'usage: bench_bag.sh' in result.stderr, result.stderr
    assert 'Traceback' not in result.stderr and '[bench_bag]' not in result.stdout, result.stdout + result.stderr
    assert not work.exists()


def test_bench_bag_refuses_a_work_dir_it_cannot_create(tmp_path):
    (tmp_path / 'file').write_text('')
    result = subprocess.run([str(REPO / 'scripts' / 'bench_bag.sh'), '--work', str(tmp_path / 'file' / 'sub')],
                            capture_output=True, text=True, timeout=120, env=_user_env())
    assert result.returncode == 2, result.stdout + result.stderr
    assert f'--work {tmp_path / "file" / "sub"}: cannot create the directory' in result.stderr, result.stderr
    assert 'Traceback' not in result.stderr, result.stderr


@pytest.mark.parametrize('name, pattern, delay, sig', [
    ('ours_recorder.log', 'recording to', 0.0, 'SIGTERM'),  # recorder_node up, the publisher starting
    ('ours_publisher.log', 'published', 0.8, 'SIGTERM'),    # waiting for recorder_node's status (_settle, in rclpy)
    ('paper_run/bag', None, 1.0, 'SIGTERM'),                # run_sim.sh recording the paper run
    ('ours_publisher.log', 'published', 0.8, 'SIGINT'),     # Ctrl-C: the same way out, 130
])
def test_bench_bag_signal_mid_run_is_one_line_and_leaves_nothing(tmp_path, name, pattern, delay, sig):
    """SIGTERM in _settle gave a 20-line RCLError traceback (rclpy's handler shut the context down under
    it); before the recorder's wait, Python's default SIGTERM left recorder_node running (issue 10 trial 3,
    item 47). In the user's environment (no ROS_DOMAIN_ID)."""
    import os
    import signal
    import time
    import uuid

    from helpers import assert_no_orphans
    marker = uuid.uuid4().hex
    work, log = tmp_path / 'work', tmp_path / 'bench.log'
    proc = subprocess.Popen([str(REPO / 'scripts' / 'bench_bag.sh'), '--messages', '20000', '--work', str(work)],
                            env=_user_env(marker), stdout=open(log, 'wb'), stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 200
        path = work / name
        while not (path.exists() and (pattern is None or pattern in path.read_text(errors='replace'))):
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text(errors='replace')
            time.sleep(0.05)
        time.sleep(delay)
        proc.send_signal(getattr(signal, sig))
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert_no_orphans(marker, log)         # first: it kills what was left, whatever else failed
    out = log.read_text(errors='replace')
    assert rc == (143 if sig == 'SIGTERM' else 130), out
    assert f'bench_bag: interrupted ({sig}); nothing measured is reported, logs in {work}' in out, out
    assert 'Traceback' not in out and 'RCLError' not in out and 'RuntimeWarning' not in out, out
