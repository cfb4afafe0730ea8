"""A full disk while the offline writers write (issue 10, trial 3 items 11-13): exit 1, one line
"cannot write PATH: No space left on device", no traceback, no truncated file left. On a real 64 KiB
tmpfs mounted for the test (needs root, as the CI machine has)."""
import subprocess
from pathlib import Path

import pytest

from helpers import run_script

REPO = Path(__file__).resolve().parents[2]
ENOSPC = "No space left on device"


def _script(tmp_path, name, *args, timeout=120):
    return run_script(tmp_path, name, *args, timeout=timeout)


@pytest.fixture
def small_disk(tmp_path):
    """A 64 KiB tmpfs of this test's own, unmounted afterwards."""
    disk = tmp_path / "small"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(disk)], capture_output=True,
                             text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs (needs root): {mounted.stderr.strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def test_simulate_disk_full_writing_the_timeseries(tmp_path, small_disk):
    out = small_disk / "run"
    code, err = _script(tmp_path, "simulate.sh", "--duration", "2", "--out", str(out), "--quiet")
    assert code == 1, err
    assert err.strip() == f"simulate: error: cannot write {out}/timeseries.npz: {ENOSPC}", err
    assert not (out / "timeseries.npz").exists()        # no truncated file left looking complete


def test_simulate_disk_full_writing_the_bag(tmp_path, small_disk):
    bag = small_disk / "bag"
    code, err = _script(tmp_path, "simulate.sh", "--duration", "5", "--out", str(tmp_path / "run"), "--quiet",
                        "--bag", str(bag))
    assert code == 1, err
    assert err.strip() == f"simulate: error: cannot write {bag}: {ENOSPC} (the incomplete bag was removed)", err
    assert not bag.exists() and list(small_disk.iterdir()) == []
    assert (tmp_path / "run" / "summary.json").is_file()   # the run's own outputs are whole


def test_analyze_disk_full_writing_a_figure(tmp_path, small_disk):
    code, err = _script(tmp_path, "simulate.sh", "--duration", "2", "--out", str(tmp_path / "run"), "--quiet",
                        "--bag")
    assert code == 0, err
    out = small_disk / "an"
    code, err = _script(tmp_path, "analyze.sh", str(tmp_path / "run" / "bag"), "--out", str(out))
    assert code == 1, err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"analyze.sh: error: cannot write {out}/") and last.endswith(f": {ENOSPC}"), err
    assert "OSError" not in err and "Errno" not in err, err
    broken = Path(last.split("cannot write ", 1)[1].rsplit(": ", 1)[0])
    assert broken.suffix in (".png", ".json", ".yaml") and not broken.exists(), err
