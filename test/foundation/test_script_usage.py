"""Each user command's usage names the command the user typed (issue 10, trial 3 item 68: analyze.sh's
read "usage: bag.sh analyze", bench_core.sh's "usage: bench_core.py", bench_ros.sh's "usage: bench_ros.py",
vehicle_emulator.sh's "usage: vehicle_emulator"). Both --help (stdout, exit 0) and a bad option (stderr,
exit 2, the usage and one error line under the same name). In the user's environment: no ROS_DOMAIN_ID."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
#: the scripts whose parser is argparse; bench_faults.sh prints its header comment for --help
ARGPARSE_SCRIPTS = ["analyze.sh", "bag.sh", "bench_bag.sh", "bench_core.sh", "bench_faults.sh", "bench_ros.sh",
                    "simulate.sh", "study.sh", "vehicle_emulator.sh"]
HELP_BY_BASH = {"bench_faults.sh"}


def run(*argv: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    return subprocess.run(["bash", str(REPO / "scripts" / argv[0]), *argv[1:]], capture_output=True, text=True,
                          timeout=180, env=env)


@pytest.mark.parametrize("script", sorted(set(ARGPARSE_SCRIPTS) - HELP_BY_BASH))
def test_help_names_the_script_typed(script):
    res = run(script, "--help")
    assert res.returncode == 0, res.stdout + res.stderr
    assert res.stdout.startswith(f"usage: {script} "), res.stdout[:300]


@pytest.mark.parametrize("script", ARGPARSE_SCRIPTS)
def test_a_bad_option_names_the_script_typed(script):
    args = ["--no-such-option"] if script not in ("bag.sh", "study.sh") else ["--no-such-option", "x"]
    res = run(script, *args)
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stderr.startswith(f"usage: {script} "), res.stderr[:300]
    assert f"\n{script}: error: " in res.stderr and "Traceback" not in res.stderr, res.stderr


def test_bag_analyze_names_bag_sh_analyze():
    """The same parser behind `bag.sh analyze`: its usage and errors name what was typed there."""
    res = run("bag.sh", "analyze")
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stderr.startswith("usage: bag.sh analyze "), res.stderr[:300]
    assert "\nbag.sh analyze: error: " in res.stderr, res.stderr
    res = run("bag.sh", "analyze", str(REPO / "no-such-bag"))
    assert res.returncode == 2 and res.stderr.startswith("bag.sh analyze: error: "), res.stderr
    res = run("analyze.sh", str(REPO / "no-such-bag"))
    assert res.returncode == 2 and res.stderr.startswith("analyze.sh: error: "), res.stderr
