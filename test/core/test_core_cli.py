"""scripts/simulate.sh end to end (real subprocess), and the plots module."""
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from affine_nh_core.closed_loop import SUMMARY_KEYS, Timeseries, run_closed_loop
from affine_nh_core.config import build_model, load_config
from affine_nh_core.plots import FIGURE_FILES, plot_paper_figures, plot_trajectory
from helpers import out_lock_env, run_with_out_lock_held

REPO = Path(__file__).resolve().parents[2]
SIMULATE = REPO / "scripts" / "simulate.sh"


def _run(*args, timeout=120):
    return subprocess.run(["bash", str(SIMULATE), *args], capture_output=True, text=True, timeout=timeout)


def test_simulate_writes_outputs(tmp_path):
    out = tmp_path / "run"
    proc = _run("--duration", "2", "--out", str(out), "--set", "controller.gamma=8")
    assert proc.returncode == 0, proc.stderr
    for name in FIGURE_FILES + ("timeseries.npz", "summary.json", "config.yaml", "trajectory.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert tuple(summary) == SUMMARY_KEYS
    assert summary["scenario"] == "paper" and summary["samples"] == 2000 and summary["duration_s"] == 2.0
    ts = Timeseries.load_npz(out / "timeseries.npz")
    assert len(ts) == 2000 and ts.e1_norm[0] == pytest.approx(summary["e1_norm_initial"])
    assert load_config(out / "config.yaml").controller.gamma == 8.0
    assert str(out) in proc.stdout and "100.0 %" in proc.stderr


@pytest.mark.parametrize("args, text", [
    (("--set", "controller.alpha1=0.3"), "controller.alpha1: must be > 0.5"),
    (("--set", "plant.colour=red"), "plant.colour: unknown key"),
    (("--set", "nonsense"), "--set needs KEY=VALUE"),
    (("--config", "/nonexistent/x.yaml"), "no such file"),
    (("--config", "/tmp"), "--config: is a directory: /tmp"),               # was "no such file" (issue 10 trial)
    (("--config", "/dev/null"), "--config: is not a regular file: /dev/null"),
    (("--rate", "-5"), "run.control_rate_hz"),
    (("--rate", "inf"), "run.control_rate_hz: must be a finite number > 0, got inf"),   # said "must be > 0, got inf"
    (("--rate", "nan"), "run.control_rate_hz: must be a finite number > 0, got nan"),   # (issue 10 trial 5, N-11)
    (("--duration", "abc"), "invalid float value"),
    (("--scenario", "moon"), "invalid choice"),
])
def test_simulate_bad_input_exit_2_without_traceback(tmp_path, args, text):
    proc = _run(*args, "--out", str(tmp_path / "x"))
    assert proc.returncode == 2, proc.stderr
    assert text in proc.stderr
    assert "Traceback" not in proc.stderr


def test_simulate_singular_run_exit_1_keeps_partial(tmp_path):
    out = tmp_path / "sing"
    proc = _run("--set", "reference.type=constant", "--set", "reference.z_d=[2.0, 0.0]", "--set", "reference.q_d0=[-1, 0, 0]",
                "--duration", "30",
                "--out", str(out), "--quiet")
    assert proc.returncode == 1, proc.stderr
    assert "SingularInputMatrixError" in proc.stderr and "Traceback" not in proc.stderr
    partial = Timeseries.load_npz(out / "timeseries_partial.npz")
    assert len(partial) > 1000 and np.all(np.isfinite(partial.tau))


def test_plots_overlay_and_trajectory(tmp_path):
    a = run_closed_loop(load_config(overrides={"run.duration": 3.0}))
    b = run_closed_loop(load_config(scenario="paper_heading_b", overrides={"run.duration": 3.0}))
    paths = plot_paper_figures([("paper B", a), ("heading B", b)], out_dir=tmp_path / "two")
    assert [p.name for p in paths] == list(FIGURE_FILES)
    assert all(p.stat().st_size > 10000 for p in paths)
    paths = plot_paper_figures([a, b], ["x", "y"], tmp_path / "labels")
    assert len(paths) == 4
    cfg = load_config(scenario="parabolic_river", overrides={"run.duration": 3.0})
    traj = plot_trajectory(run_closed_loop(cfg), tmp_path / "traj.png", stream=build_model(cfg).stream)
    assert traj.stat().st_size > 10000
    robot = run_closed_loop(load_config(scenario="wheeled_robot", overrides={"run.duration": 3.0}))
    assert plot_trajectory(robot, tmp_path / "robot.png").stat().st_size > 10000


@pytest.mark.parametrize("args, text", [
    (("--set", "reference.offset=[3, 0.785]"), "reference.offset: has no effect with reference.type=paper_sinusoid"),
    (("--set", "plant.river_width=20"), "plant.river_width: has no effect with plant.stream=linear"),
    (("--scenario", "wheeled_robot", "--set", "plant.stream_c=2"), "plant.stream_c: has no effect with plant.system"),
    (("--set", "plant.wheel_radius=0.2"), "plant.wheel_radius: has no effect with plant.system=boat_on_river"),
    (("--duration", "2", "--set", "run.duration=3"), "run.duration: given by both --duration and --set"),
    (("--rate", "500", "--set", "run.control_rate_hz=250"), "run.control_rate_hz: given by both --rate and --set"),
])
def test_cli_rejects_a_set_that_would_be_silently_ignored(tmp_path, capsys, args, text):
    from affine_nh_offline.cli import main
    assert main([*args, "--out", str(tmp_path / "x"), "--quiet"]) == 2
    assert text in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_simulate_bag_that_exists_is_refused_before_the_run(tmp_path):
    """--bag onto an existing DIR/bag: exit 2 and one line up front (no run, no outputs written)."""
    out = tmp_path / "run"
    (out / "bag").mkdir(parents=True)
    proc = _run("--duration", "2", "--bag", "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    assert "already exists" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert not (out / "summary.json").exists() and not (out / "timeseries.npz").exists()


def test_simulate_refuses_an_out_dir_holding_a_run(tmp_path):
    """A paper run with --bag, then a wheeled_robot run into the same --out: both exit 0, and DIR held the
    wheeled_robot summary beside the paper bag (issue 10 trial, T3-56). The second is refused, nothing written."""
    out, env = tmp_path / "run", out_lock_env(tmp_path)
    first = subprocess.run(["bash", str(SIMULATE), "--bag", "--duration", "1", "--quiet", "--out", str(out)],
                           capture_output=True, text=True, timeout=120, env=env)
    assert first.returncode == 0, first.stderr
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    second = subprocess.run(["bash", str(SIMULATE), "--scenario", "wheeled_robot", "--duration", "1", "--out",
                             str(out)], capture_output=True, text=True, timeout=120, env=env)
    assert second.returncode == 2, second.stderr
    assert second.stderr == (f"simulate: error: --out {out} holds a run already (summary.json, timeseries.npz, "
                             f"config.yaml, fig2_e1.png, trajectory.png, bag): choose another --out or remove it\n")
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    assert json.loads((out / "summary.json").read_text())["scenario"] == "paper"


def test_simulate_refuses_an_out_dir_another_run_is_writing(tmp_path):
    """Two simulate.sh into one --out at once both exited 0 with files of both (T3-57): the lock run_sim.sh
    takes is held here as another run would, and simulate.sh is refused naming its pid, before writing."""
    out, env = tmp_path / "run", out_lock_env(tmp_path)
    busy = run_with_out_lock_held(["bash", str(SIMULATE), "--duration", "0.5", "--quiet", "--out", str(out)], out, env,
                                  f"pid 4242: run_sim.sh --out {out}", timeout=120)
    assert busy.returncode == 2, busy.stderr
    assert busy.stderr == (f"simulate: error: --out {out} is being written by another run (pid 4242: run_sim.sh "
                           f"--out {out}); wait for it to end, or choose another --out\n")
    assert not out.exists()
    free = subprocess.run(["bash", str(SIMULATE), "--duration", "0.5", "--quiet", "--out", str(out)],
                          capture_output=True, text=True, timeout=120, env=env)   # the lock was the cause
    assert free.returncode == 0 and (out / "summary.json").exists(), free.stderr


def test_simulate_sigterm_ends_with_one_line_and_143(tmp_path):
    """SIGTERM ended simulate.sh without a word (exit 143 from the signal itself); Ctrl-C said one line
    (issue 10 trial 5, N-12). In the user's environment."""
    import os
    import signal
    import time
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    proc = subprocess.Popen([str(REPO / "scripts" / "simulate.sh"), "--duration", "1e4", "--out", str(tmp_path / "s")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 120
    while not (tmp_path / "s").exists():   # the output directory is made just before the run
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == ("simulate: interrupted (SIGTERM); files already written to the output "
                                            "directory may be incomplete"), err
    assert "Traceback" not in err, err


@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_study_interrupted_ends_with_one_line(tmp_path, sig, code):
    """Ctrl-C of study.sh robustness printed a 25-line KeyboardInterrupt traceback (issue 10 trial 6, N-19).
    Ctrl-C signals the terminal's process group: the test signals the group too."""
    import os
    import signal
    import time
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    out = tmp_path / "s"
    proc = subprocess.Popen([str(REPO / "scripts" / "study.sh"), "robustness", "--duration", "60", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    deadline = time.monotonic() + 120
    while not out.exists():   # the output directory is made just before the sweep
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    time.sleep(1.0)
    os.killpg(proc.pid, getattr(signal, sig))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert err.strip().splitlines()[-1] == (f"study.sh: interrupted ({sig}); files already written to the output "
                                            "directory may be incomplete"), err
    assert "Traceback" not in err, err


def test_study_into_a_directory_holding_a_run_or_being_written_is_refused(tmp_path):
    """study.sh took no out lock and checked nothing: a second study replaced the first's results without a word,
    two at once both said 'wrote', and a study landed in a live run's directory (issue 10 trial 6, N-21)."""
    import os
    study = tmp_path / "study"
    study.mkdir()
    (study / "robustness.json").write_text("{}")
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    again = subprocess.run([str(REPO / "scripts" / "study.sh"), "robustness", "--duration", "21", "--out", str(study)],
                           capture_output=True, text=True, timeout=120, env=env)
    assert again.returncode == 2, again.stderr
    assert again.stderr == (f"study.sh: error: --out {study} holds a run already (robustness.json): choose another "
                            "--out or remove it\n")
    assert (study / "robustness.json").read_text() == "{}"
    out, env = tmp_path / "live", out_lock_env(tmp_path)
    busy = run_with_out_lock_held([str(REPO / "scripts" / "study.sh"), "robustness", "--duration", "21", "--out",
                                   str(out)], out, env, f"pid 4242: run_sim.sh --out {out}", timeout=120)
    assert busy.returncode == 2, busy.stderr
    assert busy.stderr == (f"study.sh: error: --out {out} is being written by another run (pid 4242: run_sim.sh "
                           f"--out {out}); wait for it to end, or choose another --out\n")
    assert not out.exists()
