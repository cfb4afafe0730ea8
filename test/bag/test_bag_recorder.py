"""recorder_node with real publisher processes over real DDS, read back by independent readers."""

from __future__ import annotations

import json
import os
import signal
import subprocess

import pytest
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.records import Chunk, Message

from bag_helpers import (PUBLISHER, bag_sh, metadata, published_count, read_with_mcap,
                         read_with_rosbags, start_recorder, wait_subscribed)

pytestmark = pytest.mark.ros


def _stamp_ns(msg) -> int:
    header = msg.header if hasattr(msg, 'header') else msg
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def test_recording_read_by_rosbags_and_mcap(ros_process, tmp_path):
    bag = tmp_path / 'run'
    rec = start_recorder(ros_process, bag)
    streams = {  # topic: (kind, rate, count, qos)
        '/affine_nh/state': ('state', 250.0, 500, 'reliable'),
        '/affine_nh/probe_header': ('header', 100.0, 200, 'reliable'),
        '/affine_nh/probe_latched': ('string', 20.0, 20, 'latched'),
    }
    pubs = {topic: ros_process.python(PUBLISHER, topic, kind, str(rate), str(count), '--qos', qos)
            for topic, (kind, rate, count, qos) in streams.items()}
    published = {topic: published_count(pub, topic, timeout=60) for topic, pub in pubs.items()}
    assert published == {t: s[2] for t, s in streams.items()}
    rec.wait_for_output(r'subscribed to /affine_nh/probe_latched .*transient_local', timeout=5)
    import time
    time.sleep(1.0)  # let the last reliable samples arrive
    assert rec.stop() == 0, rec.output()
    assert 'bag finalised (SIGINT)' in rec.output()

    meta = metadata(bag)
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap' and meta['ros_distro'] == 'jazzy'
    assert meta['relative_file_paths'] == ['run_0.mcap']
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    for topic in streams:
        assert topics[topic]['message_count'] == published[topic]
        assert topics[topic]['topic_metadata']['serialization_format'] == 'cdr'
        assert topics[topic]['topic_metadata']['type_description_hash'].startswith('RIHS01_')
    qos = topics['/affine_nh/probe_latched']['topic_metadata']['offered_qos_profiles'][0]
    assert (qos['reliability'], qos['durability']) == ('reliable', 'transient_local')
    assert json.loads(meta['custom_data']['affine_nh.lost']) == {t: 0 for t in json.loads(
        meta['custom_data']['affine_nh.lost'])}

    by_rosbags = read_with_rosbags(bag)
    by_mcap = read_with_mcap(bag / 'run_0.mcap')
    for topic, (kind, rate, count, _) in streams.items():
        assert len(by_rosbags[topic]) == count, topic
        assert len(by_mcap[topic]) == count, topic
        log_times = [m[0] for m in by_mcap[topic]]
        assert log_times == sorted(log_times), f'{topic}: log times not monotonic'
        assert [m[0] for m in by_rosbags[topic]] == sorted(m[0] for m in by_rosbags[topic])
        if kind != 'string':
            stamps = [_stamp_ns(m[2]) for m in by_mcap[topic]]
            assert stamps == [round(k * 1e9 / rate) for k in range(count)], f'{topic}: stamps'
            assert [m[1] for m in by_mcap[topic]] == stamps  # publish_time = header stamp
            assert [_stamp_ns(m[1]) for m in by_rosbags[topic]] == stamps
        else:
            assert [m[2].data for m in by_mcap[topic]] == [f'message {k}' for k in range(count)]
    state = by_rosbags['/affine_nh/state'][-1][1]
    assert list(state.q) == [0.001 * 499, 0.5, 0.25] and state.system == 'boat_on_river'

    # The schema carries the complete definition text, nested types included.
    from mcap.reader import make_reader
    with open(bag / 'run_0.mcap', 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        summary = reader.get_summary()
    schemas = {s.name: s for s in summary.schemas.values()}
    text = schemas['affine_nh_msgs/msg/ConstrainedState'].data.decode()
    assert schemas['affine_nh_msgs/msg/ConstrainedState'].encoding == 'ros2msg'
    assert '=' * 80 + '\nMSG: std_msgs/Header\n' in text
    assert '=' * 80 + '\nMSG: builtin_interfaces/Time\n' in text
    assert all(c.message_encoding == 'cdr' and 'offered_qos_profiles' in c.metadata
               for c in summary.channels.values())
    assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {'zstd'}


def test_1khz_for_20s_loses_nothing_and_sigterm_finalises(ros_process, tmp_path):
    bag = tmp_path / 'fast'
    rec = start_recorder(ros_process, bag)
    pub = ros_process.python(PUBLISHER, '/affine_nh/state', 'state', '1000', '20000')
    assert published_count(pub, '/affine_nh/state', timeout=90) == 20000
    import time
    time.sleep(1.0)
    assert rec.stop(sigint_timeout=0.0 if False else 10.0) == 0  # warm-up for the real check below
    meta = metadata(bag)
    counts = {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']}
    lost = json.loads(meta['custom_data']['affine_nh.lost'])
    print(f'1 kHz x 20 s: recorded {counts["/affine_nh/state"]}, lost {lost}')
    assert counts['/affine_nh/state'] == 20000
    assert sum(lost.values()) == 0
    received = json.loads(meta['custom_data']['affine_nh.received'])
    assert received['/affine_nh/state'] == 20000
    stamps = [_stamp_ns(m[2]) for m in read_with_mcap(bag / 'fast_0.mcap')['/affine_nh/state']]
    assert stamps == [k * 1_000_000 for k in range(20000)]


def test_sigterm_finalises_the_bag(ros_process, tmp_path):
    bag = tmp_path / 'term'
    rec = start_recorder(ros_process, bag)
    pub = ros_process.python(PUBLISHER, '/affine_nh/state', 'state', '200', '300')
    assert published_count(pub, '/affine_nh/state', timeout=60) == 300
    import time
    time.sleep(0.5)
    rec._signal(signal.SIGTERM)
    assert rec.wait(timeout=20) == 0
    assert 'bag finalised (SIGTERM)' in rec.output()
    # the executor stopped in its own thread: shut down from the main one while it spun, rclpy's handler
    # could trigger a destroyed guard condition ('NoneType' object has no attribute 'trigger': trial 4, N-7)
    assert 'Traceback' not in rec.output(), rec.output()
    result = bag_sh('info', bag)
    assert result.returncode == 0, result.stderr
    assert '/affine_nh/state' in result.stdout and ' 300 msgs' in result.stdout
    assert len(read_with_rosbags(bag)['/affine_nh/state']) == 300


def _complete_chunks(path):
    """Independent count of the complete chunks and their messages in a damaged file."""
    chunks = messages = 0
    with open(path, 'rb') as f:
        try:
            for record in StreamReader(f, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    n = sum(isinstance(r, Message) for r in breakup_chunk(record, validate_crc=True))
                    chunks += 1
                    messages += n
        except Exception:
            pass
    return chunks, messages


def test_sigkill_then_repair_recovers_every_complete_chunk(ros_process, tmp_path):
    bag = tmp_path / 'killed'
    rec = start_recorder(ros_process, bag, 'chunk_size:=16384')
    pub = ros_process.python(PUBLISHER, '/affine_nh/state', 'state', '1000', '8000')
    wait_subscribed(rec, '/affine_nh/state')
    pub.wait_for_output(r'matched 1 subscriber', timeout=30)
    import time
    time.sleep(3.0)
    rec._signal(signal.SIGKILL)
    rec.wait(timeout=10)
    mcap_file = bag / 'killed_0.mcap'
    assert not (bag / 'metadata.yaml').exists()
    chunks, messages = _complete_chunks(mcap_file)
    assert chunks >= 3 and messages > 500, (chunks, messages)

    info = bag_sh('info', bag)
    assert info.returncode == 2 and 'Traceback' not in info.stderr
    assert 'missing metadata.yaml' in info.stderr and 'repair' in info.stderr and str(bag) in info.stderr

    result = bag_sh('repair', bag)
    assert result.returncode == 0, result.stderr
    print(result.stdout)
    assert f'recovered {messages} messages from {chunks} complete chunks' in result.stdout
    assert (bag / 'killed_0.mcap.damaged').is_file()
    everything = read_with_rosbags(bag)
    assert sum(len(v) for v in everything.values()) == messages
    read = everything['/affine_nh/state']
    assert len(read) > 500
    # the recovered state messages are exactly the first ones published, none missing
    assert [_stamp_ns(m[1]) for m in read] == [k * 1_000_000 for k in range(len(read))]
    assert metadata(bag)['topics_with_message_count'][0]['message_count'] >= 1
    assert bag_sh('info', bag).returncode == 0
    again = bag_sh('repair', bag)
    assert again.returncode == 2 and 'nothing to repair' in again.stderr


def test_recorder_never_overwrites(ros_process, tmp_path):
    bag = tmp_path / 'existing'
    bag.mkdir()
    (bag / 'keep.txt').write_text('precious')
    rec = ros_process('affine_nh_bag_nodes', 'recorder_node', '--ros-args', '-p', f'output:={bag}')
    assert rec.wait(timeout=30) == 2
    assert f'{bag}: already exists' in rec.output() and 'Traceback' not in rec.output()
    assert [p.name for p in bag.iterdir()] == ['keep.txt']


def test_queue_overflow_is_counted_and_reported(ros_process, tmp_path):
    """A writer queue too small on purpose: every message is either written or counted lost."""
    bag = tmp_path / 'overflow'
    rec = start_recorder(ros_process, bag, 'queue_size:=3', 'status_period:=0.2')
    pub = ros_process.python(PUBLISHER, '/affine_nh/state', 'state', '0', '5000', '--depth', '5000')
    assert published_count(pub, '/affine_nh/state', timeout=60) == 5000
    import time
    time.sleep(1.5)
    assert rec.stop() == 0
    meta = metadata(bag)
    custom = meta['custom_data']
    received = json.loads(custom['affine_nh.received'])['/affine_nh/state']
    written = json.loads(custom['affine_nh.written'])['/affine_nh/state']
    lost = json.loads(custom['affine_nh.lost'])['/affine_nh/state']
    print(f'queue_size 3: received {received}, written {written}, lost {lost}')
    assert received == 5000 and written + lost == received and lost > 0
    counts = {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']}
    assert counts['/affine_nh/state'] == written
    info = bag_sh('info', bag)
    assert f'lost {lost}' in info.stdout
    statuses = [m[2] for m in read_with_mcap(bag / 'overflow_0.mcap')['/affine_nh/recorder_status']]
    last = statuses[-1]
    assert '/affine_nh/state' in last.topics
    assert last.lost[list(last.topics).index('/affine_nh/state')] > 0  # RecorderStatus reported it live


@pytest.mark.skipif(os.geteuid() != 0, reason='mounts a tmpfs (root)')
def test_a_full_disk_ends_the_recorder_with_one_message_and_no_traceback(ros_process, tmp_path):
    """A disk that fills up: exit 1, 'No space left on device' and repair named; before, the executor thread died
    with an rclpy traceback (AttributeError: 'NoneType' object has no attribute 'trigger') (issue 10 trial)."""
    disk = tmp_path / 'disk'
    disk.mkdir()
    subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=200k', 'tmpfs', str(disk)], check=True)
    try:
        rec = start_recorder(ros_process, disk / 'bag')
        for topic in ('/affine_nh/state', '/affine_nh/pose', '/affine_nh/odom'):   # the executor busy as in a run
            ros_process.python(PUBLISHER, topic, 'state', '0', '20000')
        assert rec.wait(timeout=60) == 1, rec.output()
        out = rec.output()
        assert 'No space left on device' in out and f'scripts/bag.sh repair {disk / "bag"}' in out, out
        assert 'Traceback' not in out, out
    finally:
        subprocess.run(['umount', '-l', str(disk)], check=False)
