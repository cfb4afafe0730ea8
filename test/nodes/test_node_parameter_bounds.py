"""A node parameter that would overflow the nodes' int64 nanosecond clock is refused at start-up (exit 2),
not a traceback mid-run (issue 10 trial: --set log_period=1e300 killed controller_node with OverflowError)."""
from __future__ import annotations

from test_run_sim_failures import Run, _default_environment, _kill_leftovers  # noqa: F401 (the fixture)


def test_a_log_period_beyond_the_clock_is_refused_at_start_up(tmp_path, monkeypatch):
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "2", "--no-record", "--set", "log_period=1e300")
    assert run.wait(120) == 2, run.stdout + run.stderr
    assert "controller_node: cannot start: parameter log_period:" in run.stderr, run.stderr
    assert "out of range Min: 0.0, Max: 1000000000.0" in run.stderr, run.stderr   # rclpy's words for the range
    assert "Traceback" not in run.stderr and "run complete" not in run.stdout, run.stdout + run.stderr
    run.assert_nothing_left()
