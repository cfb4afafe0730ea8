"""replay_node over real DDS: recorded bytes, order, timing scaled by --rate, recorded QoS, /clock."""

from __future__ import annotations

import subprocess
import threading
import time

import pytest

from bag_helpers import REPO

pytestmark = pytest.mark.ros


@pytest.fixture(scope='module')
def offline_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp('replay') / 'run'
    result = subprocess.run([str(REPO / 'scripts' / 'simulate.sh'), '--duration', '1', '--rate', '200', '--out',
                             str(out), '--bag', '--quiet'], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    return out / 'bag'


def test_replay_publishes_recorded_bytes_with_scaled_timing_and_clock(offline_bag, ros_process):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from affine_nh_msgs.msg import ConstrainedState
    from rosgraph_msgs.msg import Clock

    from affine_nh_bag.bagfile import BagReader
    recorded = [data for _, _, _, data in BagReader(offline_bag).messages(topics=['/affine_nh/state'])]
    assert len(recorded) == 200

    rclpy.init()
    node = Node('replay_check')
    got, clocks = [], []
    node.create_subscription(ConstrainedState, '/affine_nh/state', lambda m: got.append((time.monotonic(), m)),
                             QoSProfile(depth=1000), raw=True)
    node.create_subscription(Clock, '/clock', lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
                             QoSProfile(depth=1000))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        replay = ros_process('affine_nh_bag_nodes', 'replay_node', '--ros-args', '-p', f'bag:={offline_bag}',
                             '-p', 'rate:=0.5', '-p', 'clock:=true', '-p', 'start_delay:=3.0',
                             '-p', "topics:=['/affine_nh/state', '/affine_nh/reference']")
        replay.wait_for_output(r'replaying', 30)
        deadline = time.monotonic() + 20
        qos = []
        while not qos and time.monotonic() < deadline:
            qos = node.get_publishers_info_by_topic('/affine_nh/state')
            time.sleep(0.05)
        assert replay.wait(timeout=60) == 0, replay.output()
        assert 'replay done: 400 messages published' in replay.output()
        time.sleep(0.5)
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    assert len(got) == len(recorded)
    for (_, data), original in zip(got, recorded):  # every message, in order, bit for bit (DDS may
        assert data[4:len(original)] == original[4:]  # pad the payload to 4 bytes, noted in byte 3)
        assert data[:2] == original[:2] and len(data) - len(original) < 4 and not any(data[len(original):])
    span = got[-1][0] - got[0][0]
    assert span >= 0.9 * (0.995 / 0.5), f'replay at rate 0.5 took {span:.3f} s for 0.995 s of bag time'
    assert qos and qos[0].qos_profile.reliability.name == 'RELIABLE'
    assert clocks and clocks == sorted(clocks) and 0 <= clocks[0] and clocks[-1] <= 1_000_000_000


def test_replay_rejects_bad_input(tmp_path, ros_process):
    missing = ros_process('affine_nh_bag_nodes', 'replay_node', '--ros-args', '-p', f'bag:={tmp_path / "nope"}')
    assert missing.wait(timeout=30) == 2
    assert f'{tmp_path / "nope"}: no such bag' in missing.output() and 'Traceback' not in missing.output()
    result = subprocess.run([str(REPO / 'scripts' / 'replay.sh'), str(tmp_path), '--controller'],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and 'missing metadata.yaml' in result.stderr and 'Traceback' not in result.stderr


@pytest.mark.parametrize('setting, named', [
    ('controller.kss=2', 'controller_node: cannot start: parameter controller.kss: unknown key'),  # the node refuses it
    ('ks=2', "--set ks=2: no node of the run (controller_node) has a parameter 'ks'; did you mean controller.ks?"),
])
def test_replay_controller_with_a_bad_set_says_why(offline_bag, tmp_path, setting, named):
    """The message and exit 2: no traceback, no abort (exit 134), no controller left running; no ROS_DOMAIN_ID set."""
    import os
    import uuid

    from helpers import assert_no_orphans

    marker = uuid.uuid4().hex
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    env['AFFINE_NH_TEST_MARKER'] = marker
    result = subprocess.run([str(REPO / 'scripts' / 'replay.sh'), str(offline_bag), '--controller', '--set', setting],
                            capture_output=True, text=True, timeout=120, env=env, stdin=subprocess.DEVNULL)
    (tmp_path / 'replay.log').write_text(result.stdout + result.stderr)
    assert result.returncode == 2, result.stdout + result.stderr
    assert 'replay.sh --controller: error: ' in result.stderr and named in result.stderr, result.stderr
    assert 'Traceback' not in result.stderr and 'terminate called' not in result.stderr, result.stderr
    assert_no_orphans(marker, tmp_path / 'replay.log')


@pytest.mark.parametrize('rate, named', [
    ('1e-300', 'parameter rate: must be at least 1e-06 (a million times slower), got 1e-300'),  # was OverflowError
    ('abc', "parameter rate: must be a number, got 'abc'"),          # was "could not convert string to float"
])
def test_replay_rate_out_of_reach_exits_2_naming_it(offline_bag, tmp_path, rate, named):
    """replay.sh --rate that no wait can hold, or not a number: exit 2, one message, no traceback (issue 10 trial)."""
    import os
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    result = subprocess.run([str(REPO / 'scripts' / 'replay.sh'), str(offline_bag), '--rate', rate],
                            capture_output=True, text=True, timeout=120, env=env, stdin=subprocess.DEVNULL)
    assert result.returncode == 2, result.stdout + result.stderr
    assert named in result.stderr and 'Traceback' not in result.stderr, result.stderr
    assert 'replay done' not in result.stdout + result.stderr


def test_replay_controller_of_another_systems_bag_names_both_systems(tmp_path):
    """A sled bag replayed into the default (boat) controller waited 10 s and said only "no control_input for
    the state stamped 0 s" (issue 10 trial); with the run's --config it is reproduced."""
    import os
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    sled = REPO / 'config' / 'sled_on_conveyor.yaml'
    made = subprocess.run([str(REPO / 'scripts' / 'simulate.sh'), '--config', str(sled), '--duration', '0.2',
                           '--out', str(tmp_path / 'sled'), '--bag', '--quiet'], capture_output=True, text=True,
                          timeout=300, env=env)
    assert made.returncode == 0, made.stderr
    bag = tmp_path / 'sled' / 'bag'
    result = subprocess.run([str(REPO / 'scripts' / 'replay.sh'), str(bag), '--controller'],
                            capture_output=True, text=True, timeout=120, env=env, stdin=subprocess.DEVNULL)
    assert result.returncode == 2, result.stdout + result.stderr
    assert (f'{bag}: recorded from the system sled_on_conveyor, but the fresh controller would run boat_on_river; '
            'pass the run\'s configuration: --config FILE') in result.stderr, result.stderr
    assert 'starting a fresh controller' not in result.stderr and 'Traceback' not in result.stderr, result.stderr
    again = subprocess.run([str(REPO / 'scripts' / 'replay.sh'), str(bag), '--controller', '--config', str(sled)],
                           capture_output=True, text=True, timeout=120, env=env, stdin=subprocess.DEVNULL)
    assert again.returncode == 0 and 'tau reproduced bit for bit' in again.stdout + again.stderr, again.stderr


def test_two_replays_on_one_domain_warn_of_each_other(offline_bag, ros_process):
    """A second publisher on a replayed topic (another replay, a live run) mixes what listeners get: the replay
    says so (two replays on domain 0 passed without a word: issue 10 trial 4, N-10)."""
    args = ['--ros-args', '-p', f'bag:={offline_bag}', '-p', 'rate:=0.5', '-p', 'start_delay:=3.0',
            '-p', "topics:=['/affine_nh/state']"]
    first = ros_process('affine_nh_bag_nodes', 'replay_node', *args)     # both named /replay, as replay.sh runs them
    second = ros_process('affine_nh_bag_nodes', 'replay_node', *args)
    assert first.wait(timeout=60) == 0 and second.wait(timeout=60) == 0, first.output() + second.output()
    for replay in (first, second):
        assert '2 publishers on /affine_nh/state, this replay and another (nodes /replay;' in replay.output(), \
            replay.output()
        assert 'its listeners get both streams, mixed' in replay.output(), replay.output()


def test_replay_controller_of_a_realtime_bag_is_refused_saying_why(tmp_path):
    """A realtime bag into --controller: exit 1 with "2966 periods differ" on stdout, nothing on stderr (issue
    10 trial 5, N-8). A realtime controller's tau is not reproducible by a lock-step replay: exit 2 saying so."""
    import os
    from test_bag_cause import _write      # a realtime bag (wall-clock stamps) as recorder_node writes it
    bag = tmp_path / 'rt'
    _write(bag, {})
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    result = subprocess.run([str(REPO / 'scripts' / 'replay.sh'), str(bag), '--controller'],
                            capture_output=True, text=True, timeout=120, env=env, stdin=subprocess.DEVNULL)
    assert result.returncode == 2, result.stdout + result.stderr
    assert result.stderr == (f'replay.sh --controller: error: {bag}: a realtime recording (wall-clock stamps): its '
                             'controller ran on its own timer, with states of varying age, so a lock-step replay '
                             'cannot reproduce its tau; --controller compares lock-step bags (scripts/run_sim.sh '
                             '--mode lockstep, the default)\n'), result.stderr


@pytest.mark.parametrize('args, line', [
    (('--rate', 'nan'), 'replay.sh: error: parameter rate: must be a finite number > 0, got nan'),
    (('--rate', 'inf'), 'replay.sh: error: parameter rate: must be a finite number > 0, got inf'),
    (('--rate', '0'), 'replay.sh: error: parameter rate: must be a finite number > 0, got 0.0'),
    (('--bogus',), "replay.sh: unknown argument '--bogus'"),
    ((), 'replay.sh: error: BAG: no such bag (neither a bag directory nor an .mcap file)'),
])
def test_replay_errors_name_the_command_typed(offline_bag, tmp_path, args, line):
    """What replay.sh's user sees for a bad option or bag: one line that begins with replay.sh, as every other
    script's; it said "replay_node: error: parameter rate: must be > 0, got nan", "[replay] unknown argument",
    and took --rate inf (issue 10 trial 5, N-15); no ROS_DOMAIN_ID set."""
    import os
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    bag = str(tmp_path / 'nope') if not args else str(offline_bag)
    result = subprocess.run([str(REPO / 'scripts' / 'replay.sh'), bag, *args],
                            capture_output=True, text=True, timeout=120, env=env, stdin=subprocess.DEVNULL)
    assert result.returncode == 2, result.stdout + result.stderr
    assert result.stderr.splitlines()[0] == line.replace('BAG', bag), result.stderr
    assert 'Traceback' not in result.stderr and 'replay done' not in result.stdout + result.stderr


@pytest.fixture(scope='module')
def two_second_bag(tmp_path_factory):
    """A 2 s offline paper run at 1 kHz as a bag (2000 lock-step periods in a few chunks), as the trial's."""
    out = tmp_path_factory.mktemp('replay2') / 'run'
    result = subprocess.run([str(REPO / 'scripts' / 'simulate.sh'), '--duration', '2', '--out', str(out), '--bag',
                             '--quiet'], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    return out / 'bag'


def _damaged_and_repaired(bag, into, which: str):
    """A copy of `bag` with bytes flipped in its middle chunk ('middle': a gap), or in that one and every later
    one ('tail': the data ends early), then `bag.sh repair`ed (as the trial did)."""
    import shutil
    from mcap.reader import make_reader

    from bag_helpers import bag_sh
    copy = into / f'{which}_bag'
    shutil.copytree(bag, copy)
    mcap = copy / 'bag_0.mcap'
    with open(mcap, 'rb') as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 3, len(chunks)
    damaged = chunks[len(chunks) // 2:] if which == 'tail' else [chunks[len(chunks) // 2]]
    data = bytearray(mcap.read_bytes())
    for chunk in damaged:   # 2 KB in the middle of each (less in a small last chunk)
        mid, half = chunk.chunk_start_offset + chunk.chunk_length // 2, min(1024, chunk.chunk_length // 8)
        data[mid - half:mid + half] = bytes(b ^ 0xFF for b in data[mid - half:mid + half])
    mcap.write_bytes(bytes(data))
    repaired = bag_sh('repair', copy)
    assert repaired.returncode == 0, repaired.stdout + repaired.stderr
    assert repaired.stdout.count('dropped chunk') == len(damaged), repaired.stdout
    return copy


def _user_replay(args, tmp_path, timeout=300):
    """replay.sh as the user runs it: no ROS_DOMAIN_ID, stderr read, nothing left running."""
    import os
    import uuid

    from helpers import assert_no_orphans
    marker = uuid.uuid4().hex
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    env['AFFINE_NH_TEST_MARKER'] = marker
    result = subprocess.run([str(REPO / 'scripts' / 'replay.sh'), *map(str, args)], capture_output=True, text=True,
                            timeout=timeout, env=env, stdin=subprocess.DEVNULL)
    (tmp_path / 'replay.log').write_text(result.stdout + result.stderr)
    assert_no_orphans(marker, tmp_path / 'replay.log')
    assert 'Traceback' not in result.stderr, result.stderr
    return result


def test_replay_controller_of_a_bag_with_a_gap_is_refused_naming_it(two_second_bag, tmp_path):
    """A dropped chunk (repaired bag): --controller ran 11 s and ended exit 1 with "615 periods differ" on stdout
    only, reading as a controller regression (issue 10 trial 6, N-16). Refused up front: exit 2, the gap named."""
    import re
    bag = _damaged_and_repaired(two_second_bag, tmp_path, 'middle')
    result = _user_replay([bag, '--controller'], tmp_path)
    assert result.returncode == 2, result.stdout + result.stderr
    assert re.fullmatch(rf'replay\.sh --controller: error: {re.escape(str(bag))} has a gap: no rows for '
                        r't = (\d\.\d{3}) \.\. (\d\.\d{3}) s \(a dropped chunk\?\): --controller needs every '
                        r'period from t = 0\n', result.stderr), result.stderr
    start, end = map(float, re.search(r't = (\S+) \.\. (\S+) s', result.stderr).groups())
    assert 0 < start < end < 2
    assert 'starting a fresh controller' not in result.stderr and 'periods differ' not in result.stdout


def test_replay_controller_of_a_bag_that_ends_early_says_so_exit_1(two_second_bag, tmp_path):
    """A repaired bag holding the first part of a run: "0 periods differ, tau reproduced bit for bit", exit 0,
    no word that it is incomplete (issue 10 trial 6, N-15). What is there is compared; stderr says the bag is
    incomplete and how many of the run's periods were compared; exit 1 (no success on incomplete data)."""
    import re
    bag = _damaged_and_repaired(two_second_bag, tmp_path, 'tail')
    result = _user_replay([bag, '--controller'], tmp_path)
    assert result.returncode == 1, result.stdout + result.stderr
    steps = int(re.search(r'(\d+) lock-step periods replayed', result.stdout).group(1))
    assert 1000 < steps < 2000, result.stdout
    assert 'max |tau_replayed - tau_recorded| = 0.000e+00, 0 periods differ' in result.stdout, result.stdout
    assert result.stderr.splitlines()[-1] == (f'replay.sh --controller: {bag} is incomplete: data ends at '
                                              f't = {steps / 1000:.3f} s of the 2 s run: {steps} of 2000 periods '
                                              'compared (a repaired bag)'), result.stderr
    assert 'tau reproduced bit for bit\n' not in result.stdout


def _interrupted_replay(bag, signame, rate, tmp_path, *args):
    """replay.sh BAG --rate R, as the user runs it, sent `signame` to its process group once it is publishing."""
    import os
    import signal
    import uuid

    from helpers import assert_no_orphans
    marker = uuid.uuid4().hex
    env = dict(os.environ, AFFINE_NH_TEST_MARKER=marker)   # (ros_domain's private domain: it publishes)
    proc = subprocess.Popen([str(REPO / 'scripts' / 'replay.sh'), str(bag), '--rate', str(rate), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    deadline = time.monotonic() + 60
    while not any('replaying' in line for line in lines) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(3.0)   # the 1 s start delay, then about 2 s of publishing
    os.killpg(proc.pid, getattr(signal, signame))
    code = proc.wait(timeout=30)
    reader.join(timeout=5)
    stdout = proc.stdout.read()
    (tmp_path / 'replay.log').write_text(stdout + ''.join(lines))
    assert_no_orphans(marker, tmp_path / 'replay.log')
    return code, stdout + ''.join(lines), ''.join(lines)


@pytest.mark.parametrize('signame, code', [('SIGINT', 130), ('SIGTERM', 143)])
def test_an_interrupted_replay_says_how_far_it_got(offline_bag, tmp_path, ros_domain, signame, code):
    """Ctrl-C of a plain replay 6 s in: exit 0 and "replay done: 17686 messages published", as a complete one
    (issue 10 trial 6, N-20). Now 128 + the signal and one stderr line: how many of the bag's messages, where."""
    import re

    from affine_nh_bag.bagfile import BagReader
    reader = BagReader(offline_bag)
    total = sum(t.message_count for t in reader.topics.values())
    got, output, stderr = _interrupted_replay(offline_bag, signame, 0.1, tmp_path)   # the bag's 1 s in 10 s
    assert got == code, output
    match = re.search(rf'^replay\.sh: interrupted \({signame}\) after (\d+) of (\d+) messages '
                      r'\(t = (\d+\.\d{3}) of (\d+\.\d{3}) s\)$', stderr, re.M)
    assert match, stderr
    published, of, at, duration = int(match[1]), int(match[2]), float(match[3]), float(match[4])
    assert of == total and 0 < published < total, stderr
    assert 0 < at < duration == round((reader.end_ns - reader.start_ns) * 1e-9, 3), stderr
    assert 'replay done' not in output, output


def test_an_interrupted_loop_says_which_pass_exit_130(offline_bag, tmp_path, ros_domain):
    """--loop ends only by a signal: it exits 130 (SIGINT) like any interrupted replay, saying what it did."""
    import re
    got, output, stderr = _interrupted_replay(offline_bag, 'SIGINT', 10, tmp_path, '--loop')   # a pass in 0.1 s
    assert got == 130, output
    match = re.search(r'^replay\.sh: interrupted \(SIGINT\) in pass (\d+) of the loop: (\d+) messages published, '
                      r'(\d+) of (\d+) in this pass \(t = \S+ of \S+ s\)$', stderr, re.M)
    assert match and int(match[1]) >= 2 and int(match[2]) > int(match[4]) >= int(match[3]), stderr
    assert 'replay done' not in output, output
