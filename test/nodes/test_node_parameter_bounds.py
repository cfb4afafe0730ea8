"""A node parameter that would overflow the nodes' int64 nanosecond clock is refused (exit 2), not a
traceback mid-run (issue 10 trial: --set log_period=1e300 killed controller_node with OverflowError):
by run_sim.sh before any node starts, and by controller_node itself at start-up."""
from __future__ import annotations

from test_run_sim_failures import Run, _default_environment, _kill_leftovers  # noqa: F401 (the fixture)


def test_a_log_period_beyond_the_clock_is_refused_at_start_up(tmp_path, monkeypatch):
    _default_environment(monkeypatch)
    run = Run(tmp_path, "--duration", "2", "--no-record", "--set", "log_period=1e300")
    assert run.wait(120) == 2, run.stdout + run.stderr
    assert ("run_sim.sh: --set log_period=1e300: parameter log_period: must be a finite number in [0, 1e9], "
            "got 1e+300") in run.stderr, run.stderr      # checked before any node (issue 10 trial 2, item 8)
    assert "Traceback" not in run.stderr and "run complete" not in run.stdout, run.stdout + run.stderr
    run.assert_nothing_left()


def test_controller_node_refuses_a_log_period_beyond_the_clock(ros_process):
    controller = ros_process("affine_nh_controller", "controller_node", "--ros-args", "-p", "log_period:=1e300",
                             activate=False)
    assert controller.wait(60) == 2, controller.describe()
    assert ("controller_node: cannot start: parameter log_period: must be a finite number in [0, 1e9], got 1e+300"
            in controller.output()), controller.describe()
    assert "Traceback" not in controller.output(), controller.describe()
