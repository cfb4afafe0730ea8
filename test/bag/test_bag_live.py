"""A bag being recorded right now (issue 10, trial 3 item 58): `bag.sh info` says so and names the
recorder's pid; `bag.sh repair`, `analyze.sh` and `replay.sh` refuse it (exit 2) and touch nothing. The
writer's lock goes with the writer on every end (finalised, SIGTERM, SIGKILL). Second line of defence:
a bag whose metadata.yaml counts other messages than its .mcap holds is never analysed as complete."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
from pathlib import Path

import pytest

from bag_helpers import REPO, bag_sh, start_recorder, start_writer, user_env

ANALYZE = REPO / 'scripts' / 'analyze.sh'
REPLAY = REPO / 'scripts' / 'replay.sh'
SIMULATE = REPO / 'scripts' / 'simulate.sh'

def _run(*argv, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([str(a) for a in argv], capture_output=True, text=True, timeout=timeout,
                          env=user_env(), stdin=subprocess.DEVNULL)


def _files(bag: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(bag.iterdir()) if p.is_file()}


def _assert_refused_live(result: subprocess.CompletedProcess, bag: Path, pid: int) -> None:
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert 'Traceback' not in result.stderr, result.stderr
    assert f'{bag}: being recorded now (recorder pid {pid}' in result.stderr, result.stderr
    assert 'missing metadata.yaml' not in result.stderr and 'repair' not in result.stderr.split('recorder pid')[1], \
        result.stderr


def test_a_bag_being_written_is_refused_and_left_alone(tmp_path):
    bag = tmp_path / 'bag'
    writer = start_writer(bag)
    try:
        before = _files(bag)
        _assert_refused_live(bag_sh('info', bag), bag, writer.pid)
        _assert_refused_live(bag_sh('info', bag / 'bag_0.mcap'), bag / 'bag_0.mcap', writer.pid)
        _assert_refused_live(bag_sh('repair', bag), bag, writer.pid)
        _assert_refused_live(bag_sh('repair', bag, '--out', tmp_path / 'fixed'), bag, writer.pid)
        _assert_refused_live(_run(ANALYZE, bag, '--out', tmp_path / 'analysis'), bag, writer.pid)
        assert _files(bag) == before                      # nothing renamed, nothing written beside it
        assert not (tmp_path / 'fixed').exists() and not (tmp_path / 'analysis').exists()
        writer.stdin.close()                              # the writer finalises: the lock goes with it
        assert writer.stdout.readline().strip() == 'closed'
        assert writer.wait(timeout=30) == 0
    finally:
        writer.kill()
        writer.wait(timeout=30)
    info = bag_sh('info', bag)
    assert info.returncode == 0 and '/affine_nh/probe' in info.stdout, info.stderr


def test_the_lock_dies_with_a_killed_writer(tmp_path):
    bag = tmp_path / 'bag'
    writer = start_writer(bag)
    writer.send_signal(signal.SIGKILL)
    writer.wait(timeout=30)
    info = bag_sh('info', bag)
    assert info.returncode == 2 and 'being recorded' not in info.stderr, info.stderr
    assert 'the recording did not finish' in info.stderr, info.stderr
    repaired = bag_sh('repair', bag)
    assert repaired.returncode == 0, repaired.stderr
    assert bag_sh('info', bag).returncode == 0


@pytest.mark.ros
@pytest.mark.parametrize('end', ['SIGINT', 'SIGTERM', 'SIGKILL'])
def test_recorder_node_holds_the_lock_until_it_ends(ros_process, tmp_path, end):
    bag = tmp_path / 'bag'
    rec = start_recorder(ros_process, bag, 'suite:=true')
    _assert_refused_live(bag_sh('info', bag), bag, rec.pid)
    _assert_refused_live(bag_sh('repair', bag), bag, rec.pid)
    if end == 'SIGINT':       # replay.sh needs the workspace: once is enough
        _assert_refused_live(_run(REPLAY, bag), bag, rec.pid)
    assert sorted(p.name for p in bag.iterdir()) == ['bag_0.mcap']
    os.kill(rec.pid, getattr(signal, end))
    code = rec.wait(timeout=60)
    info = bag_sh('info', bag)
    assert 'being recorded' not in info.stderr, info.stderr
    if end == 'SIGKILL':
        assert code == -signal.SIGKILL
        assert info.returncode == 2 and 'the recording did not finish' in info.stderr, info.stderr
    else:
        assert code == 0 and f'bag finalised ({end})' in rec.output(), rec.output()
        assert info.returncode == 0, info.stderr


@pytest.fixture(scope='module')
def offline_bag(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp('live') / 'run'
    result = _run(SIMULATE, '--duration', '3', '--out', out, '--bag', '--quiet', timeout=300)
    assert result.returncode == 0, result.stderr
    return out / 'bag'


def test_metadata_counts_that_disagree_with_the_mcap_are_never_analysed(offline_bag, tmp_path):
    """Trial 3 item 58's end state: metadata.yaml of the whole recording beside a partial .mcap of it
    (a repair moved the open file aside). analyze.sh (run_sim.sh's end check) must not report it."""
    part = tmp_path / 'part.mcap'
    data = (offline_bag / 'bag_0.mcap').read_bytes()
    part.write_bytes(data[:len(data) // 2])               # a copy cut in the middle, repaired into a bag
    assert bag_sh('repair', part, '--out', tmp_path / 'part').returncode == 0
    bag = tmp_path / 'bag'
    shutil.copytree(offline_bag, bag)
    shutil.copy(tmp_path / 'part' / 'part_0.mcap', bag / 'bag_0.mcap')
    (bag / 'bag_0.mcap.damaged').write_bytes(data)        # where the whole recording went
    analysis = _run(ANALYZE, bag, '--out', tmp_path / 'analysis', timeout=300)
    assert analysis.returncode == 2 and 'Traceback' not in analysis.stderr, analysis.stderr
    assert f'{bag}/metadata.yaml: does not describe bag_0.mcap (12000 messages listed, the .mcap holds ' in analysis.stderr, analysis.stderr
    assert 'bag_0.mcap.damaged' in analysis.stderr, analysis.stderr
    assert not (tmp_path / 'analysis' / 'summary.json').exists()
    info = bag_sh('info', bag)
    assert info.returncode == 2 and 'does not describe bag_0.mcap (12000 messages listed' in info.stderr, info.stderr
