"""`bag.sh repair` on a full disk (issue 10, trial 3 items 52, 53): exit 1 with one message naming the
repaired bag it could not write and that the original is untouched; the partial removed; and what a
repair that did not finish left behind never blocks the next one. The full disk is a small tmpfs."""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from bag_helpers import REPO, bag_sh, start_writer

SIMULATE = REPO / 'scripts' / 'simulate.sh'


@pytest.fixture(scope='module')
def killed_bag(tmp_path_factory) -> Path:
    """A 3 s offline bag cut at 70 % without metadata.yaml: what a killed recorder leaves."""
    out = tmp_path_factory.mktemp('disk') / 'run'
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    result = subprocess.run([str(SIMULATE), '--duration', '3', '--out', str(out), '--bag', '--quiet'],
                            capture_output=True, text=True, timeout=300, env=env)
    assert result.returncode == 0, result.stderr
    bag = out / 'bag'
    data = (bag / 'bag_0.mcap').read_bytes()
    (bag / 'bag_0.mcap').write_bytes(data[:len(data) * 7 // 10])
    (bag / 'metadata.yaml').unlink()
    return bag


@pytest.fixture
def small_disk(tmp_path):
    """mount(tmpfs) of a given size at tmp_path/disk; unmounted at teardown."""
    mounted = []

    def mount(size_kib: int, remount: bool = False) -> Path:
        point = tmp_path / 'disk'
        point.mkdir(exist_ok=True)
        opts = f'{"remount," if remount else ""}size={size_kib}k'
        result = subprocess.run(['mount', '-t', 'tmpfs', '-o', opts, 'tmpfs', str(point)],
                                capture_output=True, text=True)
        if result.returncode != 0:
            pytest.skip(f'cannot mount a tmpfs here ({result.stderr.strip()}); needs root')
        if not remount:
            mounted.append(point)
        return point

    yield mount
    for point in mounted:
        subprocess.run(['umount', str(point)], check=True)


def _md5(path: Path) -> str:
    return hashlib.md5(path.read_bytes()).hexdigest()


def test_repair_on_a_full_disk_fails_cleanly_and_a_retry_works(killed_bag, small_disk):
    size = (killed_bag / 'bag_0.mcap').stat().st_size
    disk = small_disk(size // 1024 + 64)              # the bag fits, its repaired copy does not
    bag = disk / 'bag'
    shutil.copytree(killed_bag, bag)
    original = _md5(bag / 'bag_0.mcap')

    result = bag_sh('repair', bag)
    assert result.returncode == 1, (result.returncode, result.stdout, result.stderr)
    assert 'Traceback' not in result.stderr and 'OSError' not in result.stderr, result.stderr
    assert result.stderr.strip().splitlines() == [
        f'bag.sh repair: error: cannot write the repaired bag {bag}/bag.repairing: No space left on device; '
        'the original is untouched (free some space and run the repair again)'], result.stderr
    assert sorted(p.name for p in bag.iterdir()) == ['bag_0.mcap']      # the partial is removed
    assert _md5(bag / 'bag_0.mcap') == original

    out = disk / 'fixed'
    result = bag_sh('repair', bag, '--out', out)
    assert result.returncode == 1 and f'cannot write the repaired bag {out}: No space left' in result.stderr, \
        result.stderr
    assert not out.exists()

    small_disk(4 * size // 1024 + 256, remount=True)  # space freed: the retry works
    result = bag_sh('repair', bag)
    assert result.returncode == 0, result.stderr
    assert bag_sh('info', bag).returncode == 0
    assert _md5(bag / 'bag_0.mcap.damaged') == original


def test_a_leftover_of_an_unfinished_repair_does_not_block_the_next(killed_bag, tmp_path):
    bag = tmp_path / 'bag'
    shutil.copytree(killed_bag, bag)
    leftover = bag / 'bag.repairing'
    leftover.mkdir()                                  # a repair killed (or out of space) half-way
    (leftover / 'bag.repairing_0.mcap').write_bytes((bag / 'bag_0.mcap').read_bytes()[:200_000])

    info = bag_sh('info', bag)
    assert info.returncode == 2 and 'not a bag' not in info.stderr, info.stderr
    assert f'run `scripts/bag.sh repair {bag}`' in info.stderr, info.stderr

    result = bag_sh('repair', bag)
    assert result.returncode == 0, (result.stdout, result.stderr)
    assert f'removed {leftover}, left by an earlier repair that did not finish' in result.stdout, result.stdout
    assert sorted(p.name for p in bag.iterdir()) == ['bag_0.mcap', 'bag_0.mcap.damaged', 'metadata.yaml']
    assert bag_sh('info', bag).returncode == 0


def test_a_foreign_repairing_directory_is_named_not_removed(killed_bag, tmp_path):
    bag = tmp_path / 'bag'
    shutil.copytree(killed_bag, bag)
    (bag / 'bag.repairing').mkdir()
    (bag / 'bag.repairing' / 'notes.txt').write_text('mine')
    result = bag_sh('repair', bag)
    assert result.returncode == 2 and 'Traceback' not in result.stderr, result.stderr
    assert f'{bag}/bag.repairing: exists and is not what an earlier repair leaves; move it away first' \
        in result.stderr, result.stderr
    assert (bag / 'bag.repairing' / 'notes.txt').read_text() == 'mine'


def test_a_repair_writing_now_is_not_removed(killed_bag, tmp_path):
    bag = tmp_path / 'bag'
    shutil.copytree(killed_bag, bag)
    writer = start_writer(bag / 'bag.repairing')      # (stands for a repair of this bag in progress)
    try:
        result = bag_sh('repair', bag)
        assert result.returncode == 2 and 'Traceback' not in result.stderr, result.stderr
        assert f'{bag}/bag.repairing: another repair (pid {writer.pid}) is writing it now; wait for it to end' \
            in result.stderr, result.stderr
        assert (bag / 'bag.repairing' / 'bag.repairing_0.mcap').is_file()
        assert sorted(p.name for p in bag.iterdir()) == ['bag.repairing', 'bag_0.mcap']
    finally:
        writer.kill()
        writer.wait(timeout=30)
