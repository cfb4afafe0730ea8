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
