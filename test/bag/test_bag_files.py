"""Bag files without ROS: the offline writer, analysis == offline summary, and every bad-input case.

The offline bag (simulate.sh --bag) is read by the independent readers too; each damaged or
foreign file gives exit code 2 and a message naming the file and the problem, never a traceback.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml
from mcap.writer import Writer

from bag_helpers import BAG_SH, REPO, bag_sh, metadata, read_with_mcap, read_with_rosbags

SIMULATE = REPO / 'scripts' / 'simulate.sh'
ANALYZE = REPO / 'scripts' / 'analyze.sh'
SUMMARY_NUMBERS = ('e1_norm_initial', 'e1_norm_at_10s', 'e1_norm_final', 'e1_dot_norm_final',
                   'theta_hat_final', 'theta_hat_max', 'e_lambda_max_abs', 'constraint_residual_max_abs')


@pytest.fixture(scope='module')
def offline_run(tmp_path_factory) -> Path:
    """A 12 s offline paper run at 200 Hz with --bag (covers e1_norm_at_10s)."""
    out = tmp_path_factory.mktemp('offline') / 'run'
    result = subprocess.run([str(SIMULATE), '--duration', '12', '--rate', '200', '--out', str(out), '--bag',
                             '--quiet'], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    return out


def _same_numbers(a: dict, b: dict, tol: float = 1e-9) -> None:
    assert a['samples'] == b['samples'] and a['scenario'] == b['scenario']
    assert a['control_rate_hz'] == pytest.approx(b['control_rate_hz'], abs=tol)
    assert a['duration_s'] == pytest.approx(b['duration_s'], abs=tol)
    for key in SUMMARY_NUMBERS:
        assert a[key] == pytest.approx(b[key], abs=tol, rel=0), key
    assert a['tau_max_abs'] == pytest.approx(b['tau_max_abs'], abs=tol, rel=0)


def test_offline_bag_is_a_rosbag2_bag_read_by_independent_readers(offline_run):
    bag = offline_run / 'bag'
    meta = metadata(bag)
    counts = {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']}
    assert counts == {f'/affine_nh/{t}': 2400 for t in ('state', 'reference', 'control_input', 'controller_status')}
    by_rosbags = read_with_rosbags(bag)
    by_mcap = read_with_mcap(bag / 'bag_0.mcap')
    for topic, count in counts.items():
        assert len(by_rosbags[topic]) == count and len(by_mcap[topic]) == count
    import numpy as np
    ts = np.load(offline_run / 'timeseries.npz')
    tau = np.array([list(m[2].tau) for m in by_mcap['/affine_nh/control_input']])
    assert np.array_equal(tau, ts['tau'])  # bit-exact float64 through the CDR encoder
    q = np.array([list(m[1].q) for m in by_rosbags['/affine_nh/state']])
    assert np.array_equal(q, ts['q'])
    ref = by_mcap['/affine_nh/reference'][5][2]
    assert len(ref.z_d_dot) == 2 and len(ref.z_d_dddot) == 2  # full reference sample: replayable


def test_analysis_of_offline_bag_equals_offline_summary(offline_run, tmp_path):
    out = tmp_path / 'analysis'
    result = subprocess.run([str(ANALYZE), str(offline_run / 'bag'), '--out', str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    for name in ('fig2_e1.png', 'fig3_e1_dot.png', 'fig4_theta_hat_e_lambda.png', 'fig5_tau.png',
                 'trajectory.png', 'summary.json'):
        assert (out / name).stat().st_size > 300, name
    from_bag = json.loads((out / 'summary.json').read_text())
    offline = json.loads((offline_run / 'summary.json').read_text())
    assert set(from_bag) == set(offline)
    _same_numbers(from_bag, offline)


def test_analysis_overlays_two_bags(offline_run, tmp_path):
    out = tmp_path / 'two'
    result = subprocess.run([str(ANALYZE), str(offline_run / 'bag'), str(offline_run / 'bag'), '--out', str(out),
                             '--labels', 'A,B'], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert (out / 'summary.json').is_file() and (out / 'summary_2.json').is_file()
    assert (out / 'fig2_e1.png').stat().st_size > 1000


def _copy_without_topic(src: Path, dst: Path, drop: str) -> None:
    from affine_nh_bag.bagfile import BagReader, BagWriter
    reader = BagReader(src)
    writer = BagWriter(dst)
    ids = {name: writer.add_topic(name, t.type, t.qos_profiles) for name, t in reader.topics.items() if name != drop}
    for topic, log_time, publish_time, data in reader.messages():
        if topic in ids:
            writer.write(ids[topic], data, log_time, publish_time)
    writer.close({'affine_nh.run': reader.custom_data.get('affine_nh.run', '{}')})


def test_analysis_of_bag_missing_a_topic_names_it_and_still_writes(offline_run, tmp_path):
    bag = tmp_path / 'partial'
    _copy_without_topic(offline_run / 'bag', bag, '/affine_nh/reference')
    out = tmp_path / 'out'
    result = subprocess.run([str(ANALYZE), str(bag), '--out', str(out)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert 'topic missing: reference' in result.stderr
    summary = json.loads((out / 'summary.json').read_text())
    offline = json.loads((offline_run / 'summary.json').read_text())
    assert summary['e1_norm_final'] == pytest.approx(offline['e1_norm_final'], abs=1e-12)  # from controller_status
    assert (out / 'fig2_e1.png').is_file() and (out / 'fig5_tau.png').is_file()


# ------------------------------------------------------------------------------------ bad input

def _assert_clean_error(result, *fragments):
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert 'Traceback' not in result.stderr and 'Traceback' not in result.stdout
    for fragment in fragments:
        assert fragment in result.stderr, (fragment, result.stderr)


def test_truncated_mcap(offline_run, tmp_path):
    bag = tmp_path / 'cut'
    shutil.copytree(offline_run / 'bag', bag)
    mcap = bag / 'bag_0.mcap'
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    _assert_clean_error(bag_sh('info', bag), str(mcap), 'truncated', 'repair')
    _assert_clean_error(subprocess.run([str(ANALYZE), str(bag)], capture_output=True, text=True), str(mcap),
                        'truncated')
    repaired = bag_sh('repair', bag)
    assert repaired.returncode == 0, repaired.stderr
    assert 'recovered' in repaired.stdout
    assert bag_sh('info', bag).returncode == 0


def _with_closed_stdout(*command: str) -> subprocess.CompletedProcess:
    """Run COMMAND with stdout a pipe whose reader is gone (as `| head -1` after its line): every write fails."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        return subprocess.run(list(command), stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=300)
    finally:
        os.close(write_end)


@pytest.mark.parametrize('command', ['info', 'repair', 'analyze'])
def test_a_closed_stdout_ends_the_bag_commands_silently_with_141(offline_run, tmp_path, command):
    bag = tmp_path / 'bag'
    shutil.copytree(offline_run / 'bag', bag)
    if command == 'repair':   # a killed recording: half the file
        data = (bag / 'bag_0.mcap').read_bytes()
        (bag / 'bag_0.mcap').write_bytes(data[: len(data) // 2])
    extra = ['--out', str(tmp_path / 'fig')] if command == 'analyze' else []
    result = _with_closed_stdout(str(BAG_SH), command, str(bag), *extra)
    assert result.returncode == 141, (result.returncode, result.stderr)   # as `yes | head`: the writer's SIGPIPE
    assert 'BrokenPipe' not in result.stderr and 'Traceback' not in result.stderr, result.stderr
    assert bag_sh('info', bag).returncode == 0   # the work was done: the bag is whole


def test_a_closed_stdout_ends_simulate_silently_with_141(tmp_path):
    out = tmp_path / 'run'
    result = _with_closed_stdout(str(SIMULATE), '--duration', '0.2', '--out', str(out), '--quiet')
    assert result.returncode == 141, (result.returncode, result.stderr)
    assert 'BrokenPipe' not in result.stderr and 'Traceback' not in result.stderr, result.stderr
    assert (out / 'summary.json').is_file()


def test_corrupt_chunk(offline_run, tmp_path):
    bag = tmp_path / 'corrupt'
    shutil.copytree(offline_run / 'bag', bag)
    mcap = bag / 'bag_0.mcap'
    data = bytearray(mcap.read_bytes())
    for i in range(2000, 2400):
        data[i] ^= 0x5A  # inside the first chunk's compressed data
    mcap.write_bytes(bytes(data))
    _assert_clean_error(subprocess.run([str(ANALYZE), str(bag), '--out', str(tmp_path / 'o')],
                                       capture_output=True, text=True), str(mcap), 'corrupt')


def test_foreign_files(tmp_path):
    not_mcap = tmp_path / 'notes.mcap'
    not_mcap.write_text('this is not an mcap file at all\n' * 10)
    _assert_clean_error(bag_sh('info', not_mcap), str(not_mcap), 'not an MCAP file')
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    _assert_clean_error(bag_sh('info', empty), str(empty), 'empty or truncated')
    foreign = tmp_path / 'foreign.mcap'
    with open(foreign, 'wb') as f:  # a valid MCAP, but JSON messages with no ROS 2 profile
        w = Writer(f)
        w.start(profile='', library='test')
        schema = w.register_schema('Point', 'jsonschema', b'{"type": "object"}')
        channel = w.register_channel('/points', 'json', schema)
        w.add_message(channel, log_time=1, data=b'{"x": 1}', publish_time=1)
        w.finish()
    _assert_clean_error(bag_sh('info', foreign), str(foreign), 'foreign MCAP', "profile ''")


def test_directory_without_metadata(offline_run, tmp_path):
    bag = tmp_path / 'nometa'
    shutil.copytree(offline_run / 'bag', bag)
    (bag / 'metadata.yaml').unlink()
    _assert_clean_error(bag_sh('info', bag), str(bag), 'missing metadata.yaml', 'repair')
    nothing = tmp_path / 'nothing'
    nothing.mkdir()
    _assert_clean_error(bag_sh('info', nothing), str(nothing), 'missing metadata.yaml', 'not a bag')
    bad_yaml = tmp_path / 'badyaml'
    shutil.copytree(offline_run / 'bag', bad_yaml)
    (bad_yaml / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n')
    _assert_clean_error(bag_sh('info', bad_yaml), str(bad_yaml / 'metadata.yaml'), 'not a rosbag2 metadata file')


def test_unknown_schema(tmp_path):
    from affine_nh_bag.bagfile import BagWriter
    bag = tmp_path / 'unknown'
    writer = BagWriter(bag)
    cid = writer.add_topic('/affine_nh/mystery', 'nonexistent_msgs/msg/Mystery')  # no .msg: empty schema
    writer.write(cid, b'\x00\x01\x00\x00\x01\x00\x00\x00', 1, 1)
    sid = writer.add_topic('/affine_nh/controller_status', 'affine_nh_msgs/msg/ControllerStatus',
                           definition='this is not ros2msg ### [[[')
    writer.write(sid, b'\x00\x01\x00\x00', 2, 2)
    writer.close()
    info = bag_sh('info', bag)
    assert info.returncode == 0 and 'schema: unknown' in info.stdout  # info still lists it
    result = subprocess.run([str(ANALYZE), str(bag), '--out', str(tmp_path / 'o')], capture_output=True, text=True)
    _assert_clean_error(result, str(bag / 'unknown_0.mcap'), '/affine_nh/controller_status')
    from affine_nh_bag.bagfile import BagError, BagReader
    with pytest.raises(BagError, match=r'topic /affine_nh/mystery: unknown schema'):
        list(BagReader(bag).messages(topics=['/affine_nh/mystery'], decode=True))


def test_metadata_yaml_matches_rosbag2_v9_layout(offline_run):
    text = (offline_run / 'bag' / 'metadata.yaml').read_text()
    info = yaml.safe_load(text)['rosbag2_bagfile_information']
    assert list(info) == ['version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
                          'topics_with_message_count', 'compression_format', 'compression_mode',
                          'relative_file_paths', 'files', 'custom_data', 'ros_distro']
    qos = info['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles']
    assert isinstance(qos, list) and qos[0]['history'] == 'keep_last' and qos[0]['deadline'] == {
        'sec': 9223372036, 'nsec': 854775807}
    assert info['files'][0]['path'] == 'bag_0.mcap' and info['files'][0]['message_count'] == info['message_count']
    assert all(isinstance(v, str) for v in info['custom_data'].values())  # rosbag2 reads a str->str map


@pytest.mark.parametrize('args, config_system', [
    (['--scenario', 'wheeled_robot'], 'wheeled_robot'),
    (['--config', str(REPO / 'config' / 'sled_on_conveyor.yaml')], 'sled_on_conveyor'),
])
def test_analysis_with_the_configuration_of_another_system_is_refused(offline_run, tmp_path, args, config_system):
    """A boat bag analysed as another system wrote its figures and summary.json with exit 0 (issue 10 trial)."""
    bag = offline_run / 'bag'
    result = subprocess.run([str(ANALYZE), str(bag), '--out', str(tmp_path / 'a'), *args],
                            capture_output=True, text=True, timeout=300)
    _assert_clean_error(result, f'{bag}: recorded from the system boat_on_river, but the configuration '
                                f'(--scenario/--config) is {config_system}')
    assert not (tmp_path / 'a' / 'summary.json').exists()


def test_analysis_as_another_scenario_of_the_same_system_is_refused(offline_run, tmp_path):
    """A paper bag analysed --scenario paper_heading_b (the same system, another input matrix) exited 0 with no
    word, and summary.json said "scenario": "paper_heading_b" (issue 10 trial 5, N-9). The bag's own
    configuration under another name is the same run: accepted, labelled with the bag's scenario."""
    bag = offline_run / 'bag'
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    result = subprocess.run([str(ANALYZE), str(bag), '--out', str(tmp_path / 'a'), '--scenario', 'paper_heading_b'],
                            capture_output=True, text=True, timeout=300, env=env)
    assert result.returncode == 2, result.stdout + result.stderr
    assert result.stderr == (f'analyze.sh: error: {bag}: recorded as the scenario paper, but the configuration '
                             '(--scenario/--config) is paper_heading_b; leave both out to use the bag\'s own, or name '
                             'paper\n'), result.stderr
    assert not (tmp_path / 'a' / 'summary.json').exists()
    same = tmp_path / 'same_as_the_run.yaml'
    shutil.copy(offline_run / 'config.yaml', same)
    accepted = subprocess.run([str(ANALYZE), str(bag), '--out', str(tmp_path / 'b'), '--config', str(same)],
                              capture_output=True, text=True, timeout=300, env=env)
    assert accepted.returncode == 0, accepted.stderr
    assert json.loads((tmp_path / 'b' / 'summary.json').read_text())['scenario'] == 'paper'


def test_a_bag_that_does_not_record_its_scenario_is_analysed_with_a_warning(offline_run, tmp_path):
    """A bag from before bags recorded the scenario (or recorded by hand) keeps working; the label --scenario
    gives it cannot be checked, and stderr says so."""
    bag = tmp_path / 'old'
    shutil.copytree(offline_run / 'bag', bag)
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())
    custom = info['rosbag2_bagfile_information']['custom_data']
    run = {k: v for k, v in json.loads(custom['affine_nh.run']).items() if k not in ('scenario', 'config')}
    custom['affine_nh.run'] = json.dumps(run)
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(info, sort_keys=False))
    result = subprocess.run([str(ANALYZE), str(bag), '--out', str(tmp_path / 'a'), '--scenario', 'paper_heading_b'],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert (f'[analyze] warning: {bag} does not record its scenario (recorded by hand, or before bags recorded it): '
            'summary.json\'s "scenario": "paper_heading_b" cannot be checked against the run') in result.stderr
    assert json.loads((tmp_path / 'a' / 'summary.json').read_text())['scenario'] == 'paper_heading_b'


def test_analysis_to_an_output_directory_that_cannot_be_made_names_it(offline_run):
    """--out /proc/x said "error: FileNotFoundError: [Errno 2] ..." (issue 10 trial)."""
    result = subprocess.run([str(ANALYZE), str(offline_run / 'bag'), '--out', '/proc/x'],
                            capture_output=True, text=True, timeout=300)
    _assert_clean_error(result, 'analyze.sh: error: /proc/x: cannot create the output directory: No such file or directory')
    assert 'FileNotFoundError' not in result.stderr


def test_info_advises_repair_only_where_repair_recovers_something(offline_run, tmp_path):
    """A bag cut before its first complete chunk: info said 'run scripts/bag.sh repair', and repair then said
    'no message could be recovered' (issue 10 trial, item 25); info says so itself now."""
    mcap = offline_run / 'bag' / 'bag_0.mcap'
    data = mcap.read_bytes()
    asserted = 0
    for cut in (8, 100, 5000):
        bag = tmp_path / f'cut{cut}'
        shutil.copytree(offline_run / 'bag', bag)
        (bag / 'bag_0.mcap').write_bytes(data[:cut])
        repaired_before = bag_sh('repair', bag, '--out', str(tmp_path / f'r{cut}'))
        if repaired_before.returncode == 0:
            continue                                    # repair recovers something there: advice is right
        info = bag_sh('info', bag)
        assert info.returncode == 2, info
        assert 'no message can be recovered from it' in info.stderr, info.stderr
        assert f'run `scripts/bag.sh repair {bag}`' not in info.stderr, info.stderr
        assert 'Traceback' not in info.stderr
        asserted += 1
    assert asserted >= 2, asserted


def test_a_second_mcap_in_a_bag_directory_is_named_not_ignored(offline_run, tmp_path):
    """Two .mcap files in one bag directory (two recordings into one --out, or a copy): info and analyze read
    the one metadata.yaml names and ignored the other silently (issue 10 trial, left items)."""
    bag = tmp_path / 'two'
    shutil.copytree(offline_run / 'bag', bag)
    shutil.copy(bag / 'bag_0.mcap', bag / 'other_0.mcap')
    info = bag_sh('info', bag)
    _assert_clean_error(info, 'other_0.mcap', 'besides bag_0.mcap')
    analyzed = subprocess.run([str(ANALYZE), str(bag), '--out', str(tmp_path / 'o')], capture_output=True, text=True)
    _assert_clean_error(analyzed, 'other_0.mcap', 'besides bag_0.mcap')
    alone = bag_sh('info', bag / 'other_0.mcap')          # either file can still be read on its own
    assert alone.returncode == 0, alone.stderr


def test_analysis_into_an_out_dir_another_run_is_writing_is_refused(offline_run, tmp_path):
    """Two analyze.sh into one --out at once both exited 0, summary of one, figures of both (issue 10 trial,
    N-25): with the out-dir lock of run_sim.sh held as another run would, analyze.sh is refused naming its pid."""
    from helpers import out_lock_env, run_with_out_lock_held
    out, env = tmp_path / 'o', out_lock_env(tmp_path)
    result = run_with_out_lock_held([str(ANALYZE), str(offline_run / 'bag'), '--out', str(out)], out, env,
                                    f'pid 4343: simulate.sh --out {out}')
    _assert_clean_error(result, f'analyze.sh: error: --out {out} is being written by another run (pid 4343: '
                                f'simulate.sh --out {out})')
    assert len(result.stderr.splitlines()) == 1, result.stderr
    assert not out.exists()


def test_analysis_into_another_runs_directory_is_refused(offline_run, tmp_path):
    """analyze.sh OTHER_BAG --out RUN_DIR replaced that run's figures and summary.json beside its own bag or
    timeseries, exit 0 (issue 10 trial 5, N-3/N-21); its own bag into its own directory (the redo run_sim.sh
    advises) still works."""
    import shutil
    other = tmp_path / 'other'
    shutil.copytree(offline_run, other)
    before = (other / 'summary.json').read_bytes()
    result = subprocess.run([str(ANALYZE), str(offline_run / 'bag'), '--out', str(other)], capture_output=True,
                            text=True, timeout=300)
    _assert_clean_error(result, f'analyze.sh: error: --out {other} holds another run (bag, timeseries.npz): its '
                                f'figures and summary.json would be replaced by those of {offline_run / "bag"}')
    assert (other / 'summary.json').read_bytes() == before
    result = subprocess.run([str(ANALYZE), str(other / 'bag'), '--out', str(other)], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr


def test_analysis_into_a_run_directory_takes_only_its_own_bag_in_any_spelling(offline_run, tmp_path):
    """analyze.sh OTHER RUN/bag --out RUN (or RUN/bag OTHER) slipped past the refusal above and wrote another run's
    summary.json or summary_2.json into RUN, exit 0; RUN/bag/bag_0.mcap, its own bag, was refused as 'another run'
    (issue 10 trial 6, N-1 and N-2)."""
    import shutil
    run = tmp_path / 'run'
    shutil.copytree(offline_run, run)
    before = (run / 'summary.json').read_bytes()
    other = str(offline_run / 'bag')
    for bags in ([other, str(run / 'bag')], [str(run / 'bag'), other]):
        result = subprocess.run([str(ANALYZE), *bags, '--out', str(run)], capture_output=True, text=True, timeout=300)
        _assert_clean_error(result, f'analyze.sh: error: --out {run} holds another run (bag, timeseries.npz): its '
                                    f'figures and summary.json would be replaced by those of {bags[0]} and {bags[1]}')
        assert (run / 'summary.json').read_bytes() == before and not (run / 'summary_2.json').exists()
    result = subprocess.run([str(ANALYZE), str(run / 'bag' / 'bag_0.mcap'), '--out', str(run)], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr


def test_analysis_into_a_studys_directory_is_refused(offline_run, tmp_path):
    """analyze.sh BAG --out STUDY_DIR wrote a summary.json and figures beside a study's results, exit 0 (issue 10
    trial 7, T-12); simulate.sh, run_sim.sh and study.sh refuse such a directory."""
    study = tmp_path / 'study'
    study.mkdir()
    (study / 'robustness.json').write_text('{}')
    result = subprocess.run([str(ANALYZE), str(offline_run / 'bag'), '--out', str(study)], capture_output=True,
                            text=True, timeout=300)
    _assert_clean_error(result, f'analyze.sh: error: --out {study} holds another run (robustness.json)')
    assert sorted(p.name for p in study.iterdir()) == ['robustness.json']


def test_analyze_of_a_ros_bag_of_a_config_run_asks_for_its_config_and_leaves_no_empty_dir(tmp_path):
    """Trial 8 U-5: a ROS bag of `run_sim.sh --config config/sled_on_conveyor.yaml` does not carry its
    configuration (the recorder's custom_data: run_scenario, no affine_nh.run). With neither --scenario nor
    --config, analyze.sh says so and asks for --config (it blamed the options left out); a contradicting
    --config keeps its message; no refusal leaves an --out directory behind; the sled's config: exit 0."""
    run = tmp_path / 'sled'
    made = subprocess.run([str(SIMULATE), '--duration', '1', '--config', str(REPO / 'config' / 'sled_on_conveyor.yaml'),
                           '--out', str(run), '--bag', '--quiet'], capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    bag = run / 'bag'
    text = yaml.safe_load((bag / 'metadata.yaml').read_text())
    custom = text['rosbag2_bagfile_information']['custom_data']
    offline = json.loads(custom.pop('affine_nh.run'))
    assert offline['config'] and offline['scenario'] == 'sled_on_conveyor'
    custom.update({'affine_nh.recorder': 'affine_nh_bag_nodes recorder_node', 'affine_nh.run_scenario': 'sled_on_conveyor',
                   'affine_nh.run_duration_s': '1.0', 'affine_nh.run_control_rate_hz': '1000.0'})
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(text, sort_keys=False))
    for args in ((), ('--out', tmp_path / 'new')):
        result = subprocess.run([str(ANALYZE), str(bag), *map(str, args)], capture_output=True, text=True, timeout=300)
        _assert_clean_error(result, f'{bag}: recorded from the system sled_on_conveyor with a configuration file the '
                            'bag does not carry: pass --config FILE (e.g. config/sled_on_conveyor.yaml)')
        assert 'leave both out' not in result.stderr and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert not (tmp_path / 'new').exists() and not (run / 'bag_analysis').exists()
    paper = subprocess.run([str(ANALYZE), str(bag), '--config', str(REPO / 'config' / 'paper.yaml'), '--out',
                            str(tmp_path / 'new')], capture_output=True, text=True, timeout=300)
    _assert_clean_error(paper, 'recorded from the system sled_on_conveyor, but the configuration (--scenario/--config) '
                        'is boat_on_river; leave both out')
    assert not (tmp_path / 'new').exists()
    own = subprocess.run([str(ANALYZE), str(bag), '--config', str(REPO / 'config' / 'sled_on_conveyor.yaml'),
                          '--out', str(tmp_path / 'new')], capture_output=True, text=True, timeout=300)
    assert own.returncode == 0, own.stderr
    assert json.loads((tmp_path / 'new' / 'summary.json').read_text())['scenario'] == 'sled_on_conveyor'
