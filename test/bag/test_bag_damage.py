"""Damaged bags as a user meets them (issue 10, items 7 and 9): `bag.sh info` names the damaged chunk and
suggests repair; `bag.sh repair` drops exactly that chunk, keeps every intact one after it, reports
what was dropped, writes a valid bag and keeps the original. Also: simulated time in `bag.sh info`,
and a directory that is not a bag is called so (no repair advice)."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from bag_helpers import REPO, bag_sh, metadata, read_with_rosbags

SIMULATE = REPO / 'scripts' / 'simulate.sh'


@pytest.fixture(scope='module')
def offline_bag(tmp_path_factory) -> Path:
    """A 6 s offline paper run at 1 kHz as a bag: 4 topics x 6000 messages in ~9 chunks."""
    out = tmp_path_factory.mktemp('damage') / 'run'
    result = subprocess.run([str(SIMULATE), '--duration', '6', '--out', str(out), '--bag', '--quiet'],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    return out / 'bag'


def _flip_middle(mcap: Path, n: int = 2048, where: str = 'chunk') -> None:
    """Flip n bytes in the middle of the middle chunk's data, or of the message index that follows it."""
    from mcap.reader import make_reader
    with open(mcap, 'rb') as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    chunk = chunks[len(chunks) // 2]
    if where == 'chunk':
        mid = chunk.chunk_start_offset + chunk.chunk_length // 2
    else:
        mid = chunk.chunk_start_offset + chunk.chunk_length + chunk.message_index_length // 2
        n = 64
    data = bytearray(mcap.read_bytes())
    data[mid - n // 2:mid + n // 2] = bytes(b ^ 0xFF for b in data[mid - n // 2:mid + n // 2])
    mcap.write_bytes(bytes(data))


def test_repair_drops_the_damaged_chunk_keeps_the_rest_and_the_original(offline_bag, tmp_path):
    bag = tmp_path / 'bag'
    shutil.copytree(offline_bag, bag)
    _flip_middle(bag / 'bag_0.mcap')
    damaged_bytes = (bag / 'bag_0.mcap').read_bytes()

    info = bag_sh('info', bag)
    assert info.returncode == 2 and 'Traceback' not in info.stderr, info.stderr
    assert re.search(r'damaged: chunk \d+ at byte \d+', info.stderr), info.stderr
    assert f'scripts/bag.sh repair {bag}' in info.stderr, info.stderr

    repaired = bag_sh('repair', bag)
    assert repaired.returncode == 0 and 'Traceback' not in repaired.stderr, repaired.stdout + repaired.stderr
    dropped = re.findall(r'^dropped chunk \d+ at byte \d+, log time (\d+) \.\. (\d+) ns .*?; (.*)$',
                         repaired.stdout, re.M)
    assert len(dropped) == 1, repaired.stdout
    start, end, per_topic = int(dropped[0][0]), int(dropped[0][1]), dict(
        (t, int(n)) for t, n in re.findall(r'(/\S+): (\d+)', dropped[0][2]))
    kept = read_with_rosbags(bag)                          # an independent reader accepts the result
    for topic in ('/affine_nh/state', '/affine_nh/reference', '/affine_nh/control_input',
                  '/affine_nh/controller_status'):
        assert len(kept[topic]) + per_topic[topic] == 6000, (topic, per_topic)   # exactly what was dropped
        stamps = [t for t, _ in kept[topic]]
        assert not any(start < t < end for t in stamps)     # (chunks may share their boundary stamps)
        assert max(stamps) == 5_999_000_000                # every chunk after the damaged one is kept
    meta = metadata(bag)
    assert {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']} == \
        {topic: len(msgs) for topic, msgs in kept.items()}
    assert (bag / 'bag_0.mcap.damaged').read_bytes() == damaged_bytes      # the original is kept
    assert (bag / 'metadata.yaml.damaged').is_file()
    assert bag_sh('info', bag).returncode == 0
    again = bag_sh('repair', bag)
    assert again.returncode == 2 and 'nothing to repair' in again.stderr, again.stderr


def test_repair_out_leaves_the_damaged_bag_untouched(offline_bag, tmp_path):
    bag, out = tmp_path / 'bag', tmp_path / 'fixed'
    shutil.copytree(offline_bag, bag)
    _flip_middle(bag / 'bag_0.mcap')
    before = (bag / 'bag_0.mcap').read_bytes()
    repaired = bag_sh('repair', bag, '--out', out)
    assert repaired.returncode == 0, repaired.stderr
    assert 'dropped chunk' in repaired.stdout
    assert (bag / 'bag_0.mcap').read_bytes() == before and sorted(p.name for p in bag.iterdir()) == \
        ['bag_0.mcap', 'metadata.yaml']
    assert bag_sh('info', out).returncode == 0


def _script(name: str, *args, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(['bash', str(REPO / 'scripts' / name), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def test_analyze_and_replay_of_a_damaged_bag_say_what_info_says_exit_2(offline_bag, tmp_path):
    """A corrupt chunk: analyze.sh and replay.sh (plain and --controller) give bag.sh info's one message
    (damaged chunk N ..., run scripts/bag.sh repair), exit 2, no ZstdError traceback."""
    bag = tmp_path / 'bag'
    shutil.copytree(offline_bag, bag)
    _flip_middle(bag / 'bag_0.mcap')
    info = bag_sh('info', bag)
    said = re.search(r'damaged: chunk \d+ at byte \d+[^.]*', info.stderr)
    assert info.returncode == 2 and said, info.stderr
    for name, args in (('analyze.sh', (bag, '--out', tmp_path / 'analysis')), ('replay.sh', (bag,)),
                       ('replay.sh', (bag, '--controller'))):
        proc = _script(name, *args)
        assert proc.returncode == 2, (name, args, proc.stderr)
        assert 'Traceback' not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert said.group(0) in proc.stderr and f'scripts/bag.sh repair {bag}' in proc.stderr, proc.stderr
    assert not (tmp_path / 'analysis' / 'summary.json').exists()


def test_a_damaged_message_index_is_found_and_rewritten_losing_nothing(offline_bag, tmp_path):
    bag = tmp_path / 'bag'
    shutil.copytree(offline_bag, bag)
    _flip_middle(bag / 'bag_0.mcap', where='index')
    info = bag_sh('info', bag)
    assert info.returncode == 2 and 'does not match chunk' in info.stderr, info.stdout + info.stderr
    repaired = bag_sh('repair', bag)
    assert repaired.returncode == 0 and 'rewrote message index at byte' in repaired.stdout, repaired.stdout
    assert 'dropped' not in repaired.stdout
    assert {t: len(m) for t, m in read_with_rosbags(bag).items()} == {
        t: 6000 for t in ('/affine_nh/state', '/affine_nh/reference', '/affine_nh/control_input',
                          '/affine_nh/controller_status')}
    assert bag_sh('info', bag).returncode == 0


def test_info_shows_simulated_time_of_a_lockstep_bag(tmp_path):
    """A lock-step run simulates faster than the wall clock: /clock runs 5x faster than the log time."""
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from affine_nh_bag.bagfile import BagWriter
    writer = BagWriter(tmp_path / 'lockstep')
    channel = writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
    for k in range(1000):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(k * 10_000_000, 1_000_000_000)
        writer.write(channel, serialize_message(msg), log_time=1_000_000_000_000 + k * 2_000_000)
    writer.close()
    info = bag_sh('info', tmp_path / 'lockstep')
    assert info.returncode == 0, info.stderr
    assert 'Duration:     1.998 s (wall clock, log time)' in info.stdout, info.stdout
    assert 'Simulated:    9.990 s (from /clock; 5 simulated s per wall s)' in info.stdout, info.stdout
    assert '500.00 Hz' in info.stdout and '100.00/sim s' in info.stdout, info.stdout


def test_info_and_repair_of_a_directory_that_is_not_a_bag(tmp_path):
    (tmp_path / 'stray.mcap').write_bytes(b'\x89MCAP0\r\n')
    (tmp_path / 'notes.txt').write_text('not a bag\n')
    for command in ('info', 'repair'):
        res = bag_sh(command, tmp_path)
        assert res.returncode == 2 and 'Traceback' not in res.stderr, res.stderr
        assert 'not a bag directory' in res.stderr, res.stderr
        assert f'repair {tmp_path}' not in res.stderr, res.stderr


def test_analyze_of_a_repaired_bag_reports_it_incomplete_and_keeps_the_configured_rate(offline_bag, tmp_path):
    """A repaired bag (one chunk dropped): a warning naming the missing span, "complete": false and the gaps
    in summary.json, the figures still written; the rate is the configured one, not rows / duration
    (also for a bag without the offline run's own info, like a recorder_node bag)."""
    import json
    import sys
    bag, fixed = tmp_path / 'bag', tmp_path / 'fixed'
    shutil.copytree(offline_bag, bag)
    _flip_middle(bag / 'bag_0.mcap')
    repaired = bag_sh('repair', bag, '--out', fixed)
    start, end = (int(v) * 1e-9 for v in re.search(r'log time (\d+) \.\. (\d+) ns', repaired.stdout).groups())
    proc = _script('analyze.sh', fixed, '--out', tmp_path / 'analysis')
    assert proc.returncode == 0, proc.stderr
    warning = re.search(r'warning: .* incomplete: no rows for t = ([\d.]+) to ([\d.]+) s', proc.stderr)
    assert warning, proc.stderr
    assert float(warning.group(1)) <= start + 0.002 and float(warning.group(2)) >= end - 0.002, proc.stderr
    summary = json.loads((tmp_path / 'analysis' / 'summary.json').read_text())
    assert summary['complete'] is False and len(summary['gaps']) == 1 and 'dropped 1 damaged chunk' in summary['repaired']
    assert summary['gaps'][0]['start_s'] <= start + 0.002 and summary['gaps'][0]['end_s'] >= end - 0.002
    assert summary['control_rate_hz'] == 1000.0 and summary['samples'] < 6000
    assert (tmp_path / 'analysis' / 'fig2_e1.png').stat().st_size > 300
    sys.path.insert(0, str(REPO / 'src' / 'affine_nh_bag'))
    from affine_nh_bag.analysis import read_rows, summary_of
    rows = read_rows(fixed)
    rows.run_info = {}                      # no affine_nh.run nor rate in the meta: it comes from the configuration
    for key in ('control_rate_hz', 'duration_s'):
        rows.timeseries.meta.pop(key, None)
    bare = summary_of(rows, 'paper', 1000.0)
    assert bare['control_rate_hz'] == 1000.0 and bare['duration_s'] == pytest.approx(6.0, abs=1e-9)
    intact = read_rows(offline_bag)
    assert not intact.gaps and not intact.repaired and 'complete' not in summary_of(intact, 'paper', 1000.0)


def test_analyze_of_a_lockstep_bag_with_a_few_periods_missing_says_incomplete(offline_bag, tmp_path):
    """Simulated-time rows sit on the exact grid k * Ts: 40 periods missing (0.04 s, far below the 0.5 s
    gap rule for wall-clock stamps) are lost data, named with their span, and "complete": false."""
    import json
    from affine_nh_bag.bagfile import BagReader, BagWriter
    reader = BagReader(offline_bag)
    holed = tmp_path / 'holed'
    writer = BagWriter(holed, max_chunk_interval_s=None)
    channels = {name: writer.add_topic(name, info.type, info.qos_profiles)
                for name, info in reader.topics.items()}
    for topic, log_time, publish_time, data in reader.messages():
        if not (2_000_000_000 <= log_time < 2_040_000_000):     # t = 2.000 .. 2.039 s left out
            writer.write(channels[topic], data, log_time, publish_time)
    writer.close(dict(reader.custom_data))
    proc = _script('analyze.sh', holed, '--out', tmp_path / 'analysis')
    assert proc.returncode == 0, proc.stderr
    assert re.search(r'warning: .* incomplete: no rows for t = 2\.000 to 2\.040 s', proc.stderr), proc.stderr
    summary = json.loads((tmp_path / 'analysis' / 'summary.json').read_text())
    assert summary['complete'] is False and summary['gaps'][0]['start_s'] == 2.0, summary
    complete = _script('analyze.sh', offline_bag, '--out', tmp_path / 'whole')
    assert complete.returncode == 0 and 'incomplete' not in complete.stderr, complete.stderr
    assert 'complete' not in json.loads((tmp_path / 'whole' / 'summary.json').read_text())


def test_analyze_of_a_bag_whose_data_ends_before_the_run_says_incomplete(offline_bag, tmp_path):
    """A bag cut at t = 4 s of a 6 s run (a bridge deactivated mid-run, issue 10 trial 2 item 18): no gap in
    the rows, but they do not cover the run's duration (the bag's run info says 6 s): "complete": false and
    where the data ends. Half a period short of the duration is still complete (round(duration x rate))."""
    import json
    from affine_nh_bag.bagfile import BagReader, BagWriter

    def cut(name: str, end_ns: int) -> Path:
        reader = BagReader(offline_bag)
        writer = BagWriter(tmp_path / name, max_chunk_interval_s=None)
        channels = {n: writer.add_topic(n, info.type, info.qos_profiles) for n, info in reader.topics.items()}
        for topic, log_time, publish_time, data in reader.messages():
            if log_time < end_ns:
                writer.write(channels[topic], data, log_time, publish_time)
        writer.close(dict(reader.custom_data))
        return tmp_path / name

    proc = _script('analyze.sh', cut('cut', 4_000_000_000), '--out', tmp_path / 'analysis')
    assert proc.returncode == 0, proc.stderr
    assert 'incomplete: data ends at t = 4.000 s of the 6 s run' in proc.stderr, proc.stderr
    summary = json.loads((tmp_path / 'analysis' / 'summary.json').read_text())
    assert summary['complete'] is False and summary['data_ends_s'] == 4.0 and summary['gaps'] == [], summary
    info = _script('bag.sh', 'info', tmp_path / 'cut')     # info says it too (it did not: trial 5, N-17)
    assert info.returncode == 0 and 'Incomplete:   data ends at t = 4.000 s of the 6 s run' in info.stdout, info.stdout
    info = _script('bag.sh', 'info', offline_bag)
    assert info.returncode == 0 and 'Incomplete:' not in info.stdout, info.stdout
    # the last period alone missing is lost data too (simulated time: an exact grid)
    proc = _script('analyze.sh', cut('last', 5_999_000_000), '--out', tmp_path / 'last')
    assert 'incomplete: data ends at t = 5.999 s of the 6 s run' in proc.stderr, proc.stderr


@pytest.mark.parametrize('how', ['counts', 'missing'])
def test_repair_of_a_complete_mcap_rewrites_only_metadata_yaml_and_the_bag_stays_complete(offline_bag, tmp_path, how):
    """Trial 8 U-8: metadata.yaml edited wrong (or gone) beside a complete .mcap. repair rewrites
    metadata.yaml alone from the .mcap: the .mcap byte for byte the same, no .mcap.damaged, every message
    kept, and the bag not marked repaired (analyze: no "incomplete", "complete" not false)."""
    import json
    bag = tmp_path / 'bag'
    shutil.copytree(offline_bag, bag)
    good_meta = metadata(bag)
    mcap_bytes = (bag / 'bag_0.mcap').read_bytes()
    if how == 'counts':
        wrong = yaml.safe_load((bag / 'metadata.yaml').read_text())
        wrong['rosbag2_bagfile_information']['message_count'] = 999999
        (bag / 'metadata.yaml').write_text(yaml.safe_dump(wrong))
        info = bag_sh('info', bag)
        assert info.returncode == 2 and 'does not describe bag_0.mcap' in info.stderr, info.stderr
    else:
        (bag / 'metadata.yaml').unlink()
    repaired = bag_sh('repair', bag)
    assert repaired.returncode == 0 and 'Traceback' not in repaired.stderr, repaired.stdout + repaired.stderr
    assert 'metadata.yaml rewritten from the complete bag_0.mcap' in repaired.stdout, repaired.stdout
    assert '24000 messages' in repaired.stdout and 'dropped chunk' not in repaired.stdout, repaired.stdout
    assert (bag / 'bag_0.mcap').read_bytes() == mcap_bytes
    assert not (bag / 'bag_0.mcap.damaged').exists()
    assert (bag / 'metadata.yaml.damaged').is_file() == (how == 'counts')
    meta = metadata(bag)
    assert 'affine_nh.repaired' not in meta['custom_data']
    for key in ('message_count', 'topics_with_message_count', 'starting_time', 'duration', 'custom_data',
                'relative_file_paths', 'files'):
        assert meta[key] == good_meta[key], key
    info = bag_sh('info', bag)
    assert info.returncode == 0 and 'affine_nh.repaired' not in info.stdout, info.stdout + info.stderr
    proc = _script('analyze.sh', bag, '--out', tmp_path / 'analysis', timeout=300)
    assert proc.returncode == 0 and 'incomplete' not in proc.stderr, proc.stderr
    assert 'complete' not in json.loads((tmp_path / 'analysis' / 'summary.json').read_text())
    again = bag_sh('repair', bag)
    assert again.returncode == 2 and 'nothing to repair' in again.stderr, again.stderr
