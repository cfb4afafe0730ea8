"""scripts/env.sh, the installed executables, the ros_domain fixture and the process helpers."""

from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import helpers
from helpers import RosProcess, executable_path

REPO = Path(__file__).resolve().parents[2]
ENV_SH = REPO / "scripts" / "env.sh"


def bash(script: str, cwd: Path = REPO, env: dict | None = None) -> subprocess.CompletedProcess:
    base = {k: v for k, v in os.environ.items()
            if not k.startswith(("AMENT_", "COLCON_", "ROS_", "_ROS_WHEELS", "AFFINE_NH_", "FASTRTPS_"))
            and k not in ("PYTHONPATH", "LD_LIBRARY_PATH", "CMAKE_PREFIX_PATH", "VIRTUAL_ENV")}
    base.update(env or {})
    return subprocess.run(["bash", "-c", script], cwd=cwd, env=base, capture_output=True, text=True,
                          timeout=120)


def test_env_sh_is_idempotent_and_keeps_shell_options(tmp_path):
    result = bash(textwrap.dedent(f"""\
        set -eu
        source '{ENV_SH}'
        first="$PATH|$LD_LIBRARY_PATH|$AMENT_PREFIX_PATH|$PYTHONPATH|$CMAKE_PREFIX_PATH"
        source '{ENV_SH}'
        second="$PATH|$LD_LIBRARY_PATH|$AMENT_PREFIX_PATH|$PYTHONPATH|$CMAKE_PREFIX_PATH"
        [ "$first" = "$second" ] || {{ echo "CHANGED"; echo "$first"; echo "$second"; }}
        echo "OPTS=$-"
        echo "RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE CHECK=$ROS_PYTHON_CHECK_FIELDS"
        python -c 'import rclpy, affine_nh_msgs.msg, affine_nh_core; print("IMPORTED")'
        """), cwd=tmp_path)  # from another directory
    assert result.returncode == 0, result.stdout + result.stderr
    assert "CHANGED" not in result.stdout, result.stdout
    opts = result.stdout.split("OPTS=")[1].split()[0]
    assert "e" in opts and "u" in opts, opts
    assert "RANGE=LOCALHOST CHECK=1" in result.stdout
    assert "IMPORTED" in result.stdout


NODE_WITH_PUBLISHER = """
import rclpy
from rclpy.node import Node
from std_msgs.msg import String
rclpy.init()
node = Node("profile_check")
node.create_publisher(String, "profile_check", 10)
print("NODE OK")
node.destroy_node()
rclpy.shutdown()
"""


def test_env_sh_sets_the_fastdds_profile_and_fastdds_parses_it(tmp_path, ros_domain):
    script = tmp_path / "node.py"
    script.write_text(NODE_WITH_PUBLISHER)
    result = bash(f"source '{ENV_SH}'; echo PROFILES=$FASTRTPS_DEFAULT_PROFILES_FILE; python '{script}'",
                  env={"ROS_DOMAIN_ID": str(ros_domain)})
    assert f"PROFILES={REPO}/config/fastdds_profiles.xml" in result.stdout, result.stdout + result.stderr
    assert "NODE OK" in result.stdout and "XMLPARSER" not in result.stdout + result.stderr, \
        result.stdout + result.stderr
    # the user's own profile file is kept, and a broken one is what this check would see
    broken = tmp_path / "broken.xml"
    broken.write_text(REPO.joinpath("config", "fastdds_profiles.xml").read_text().replace("<sec>0</sec>",
                                                                                          "<sec>zero</sec>"))
    result = bash(f"source '{ENV_SH}'; echo PROFILES=$FASTRTPS_DEFAULT_PROFILES_FILE; python '{script}'",
                  env={"ROS_DOMAIN_ID": str(ros_domain), "FASTRTPS_DEFAULT_PROFILES_FILE": str(broken)})
    assert f"PROFILES={broken}" in result.stdout
    assert "XMLPARSER" in result.stdout + result.stderr, result.stdout + result.stderr


def test_picked_ros_domain_stays_locked_while_the_shell_runs():
    """scripts/ros_domain.sh (run_sim.sh, bench_ros.sh): the picked id's lock is held by the calling shell."""
    result = bash(textwrap.dedent(f"""\
        source '{REPO}/scripts/ros_domain.sh'
        affine_nh_pick_domain
        echo "ID=$ROS_DOMAIN_ID"
        if flock -n /tmp/affine_nh_domains/run_sim-$ROS_DOMAIN_ID.lock true; then echo FREE; else echo HELD; fi
        echo "stderr still reaches the caller" >&2
        """))
    assert result.returncode == 0, result.stdout + result.stderr
    picked = int(result.stdout.split("ID=")[1].split()[0])
    assert 1 <= picked <= 49 and "HELD" in result.stdout, result.stdout
    assert "stderr still reaches the caller" in result.stderr    # the picker once sent it to /dev/null for good
    kept = bash(f"source '{REPO}/scripts/ros_domain.sh'; affine_nh_pick_domain; echo ID=$ROS_DOMAIN_ID",
                env={"ROS_DOMAIN_ID": "77"})
    assert "ID=77" in kept.stdout, kept.stdout + kept.stderr


def test_picker_skips_a_domain_where_a_process_without_lock_lives():
    """A node started by hand (ROS_DOMAIN_ID=k, no lock) makes the picker prefer another free domain (issue 10 G).
    RANDOM is seeded so that the picker's first candidate is k; k is chosen free and rested (no run for 30 s)."""
    result = bash(textwrap.dedent(f"""\
        source '{REPO}/scripts/ros_domain.sh'
        for seed in $(seq 1 200); do
            RANDOM=$seed; k=$(( RANDOM % 49 + 1 ))
            lock=/tmp/affine_nh_domains/run_sim-$k.lock
            [[ " $(affine_nh_domains_in_use | tr '\\n' ' ') " == *" $k "* ]] && continue
            [ -n "$(find "$lock" -newermt '-40 seconds' 2>/dev/null)" ] && continue
            {{ [ ! -e "$lock" ] || flock -n "$lock" true; }} && break
        done
        ROS_DOMAIN_ID=$k sleep 60 &
        stray=$!
        sleep 0.2
        echo "IN_USE=$(affine_nh_domains_in_use | tr '\\n' ,)"
        RANDOM=$seed; affine_nh_pick_domain
        echo "K=$k PICKED=$ROS_DOMAIN_ID"
        kill $stray
        """))
    assert result.returncode == 0, result.stdout + result.stderr
    k = result.stdout.split("K=")[1].split()[0]
    assert f",{k}," in "," + result.stdout.split("IN_USE=")[1].split()[0], result.stdout
    assert f"PICKED={k}\n" not in result.stdout and "PICKED=" in result.stdout, result.stdout


def test_env_sh_keeps_the_users_discovery_range():
    result = bash(f"source '{ENV_SH}'; echo RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE",
                  env={"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})
    assert "RANGE=SUBNET" in result.stdout, result.stdout + result.stderr


def test_env_sh_in_an_unbuilt_checkout_says_so_and_does_not_exit_the_shell(tmp_path):
    fake = tmp_path / "checkout"
    (fake / "scripts").mkdir(parents=True)
    (fake / "scripts" / "env.sh").write_text(ENV_SH.read_text())
    (fake / ".venv").symlink_to(REPO / ".venv")  # a venv, but no ros2_ws/install
    result = bash(f"set -u; source '{fake}/scripts/env.sh'; echo rc=$?; echo OPTS=$-; echo STILL-HERE",
                  env={"AFFINE_NH_FORCE_VENV": "1"})
    assert "STILL-HERE" in result.stdout and "rc=1" in result.stdout, result.stdout + result.stderr
    assert "not built" in result.stderr and "scripts/setup.sh" in result.stderr, result.stderr
    assert "u" in result.stdout.split("OPTS=")[1].split()[0]
    (fake / ".venv").unlink()
    result = bash(f"source '{fake}/scripts/env.sh'; echo rc=$?", env={"AFFINE_NH_FORCE_VENV": "1"})
    assert "rc=1" in result.stdout and "setup.sh" in result.stderr, result.stdout + result.stderr


def _console_scripts(setup_py: Path) -> list[str]:
    """The console_scripts names declared in a setup.py (parsed, not executed)."""
    names = []
    for node in ast.walk(ast.parse(setup_py.read_text())):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    names += [ast.literal_eval(e).split("=")[0].strip() for e in value.elts]
    return names


DECLARED = [(p.parent.name, exe) for p in sorted((REPO / "src").glob("*/setup.py"))
            for exe in _console_scripts(p)]


@pytest.mark.parametrize("package,executable", DECLARED, ids=[f"{p}/{e}" for p, e in DECLARED])
def test_every_declared_executable_is_where_ros2_run_finds_it(package, executable):
    path = executable_path(package, executable)
    shebang = path.read_text().splitlines()[0]
    interpreter = shebang[2:].split()[0]
    assert shebang.startswith("#!") and os.access(interpreter, os.X_OK), shebang
    # Its interpreter resolves to this environment's (the venv's), so it sees our packages.
    assert Path(interpreter).resolve() == Path(sys.executable).resolve() or \
        Path(interpreter).parent.parent.resolve() == Path(sys.prefix).resolve(), (shebang, sys.executable)


def test_ros_domain_is_exclusive_across_processes(ros_domain):
    assert 50 <= ros_domain <= 101 and os.environ["ROS_DOMAIN_ID"] == str(ros_domain)
    probe = textwrap.dedent(f"""\
        import fcntl, os, sys
        fd = os.open('{helpers.DOMAIN_LOCK_DIR}/{ros_domain}.lock', os.O_RDWR)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            print('HELD')
        else:
            print('FREE')
        """)
    held = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert held.stdout.strip() == "HELD", held.stdout + held.stderr
    other, fd = helpers.acquire_domain()  # this process can take another one, never the same
    try:
        assert other != ros_domain
    finally:
        os.close(fd)
    freed = subprocess.run([sys.executable, "-c", probe.replace(str(ros_domain), str(other))],
                           capture_output=True, text=True, timeout=60)
    assert freed.stdout.strip() == "FREE", freed.stdout + freed.stderr


STUBBORN = textwrap.dedent("""\
    import signal, sys, time
    for name in sys.argv[1:]:
        signal.signal(getattr(signal, name), lambda *a: print('ignored', a[0], flush=True))
    print('up', flush=True)
    while True:
        time.sleep(0.05)
    """)


@pytest.mark.parametrize("ignored,expected_signal", [
    ((), signal.SIGINT), (("SIGINT",), signal.SIGTERM), (("SIGINT", "SIGTERM"), signal.SIGKILL)])
def test_stop_escalates_sigint_sigterm_sigkill(tmp_path, ignored, expected_signal):
    script = tmp_path / "stubborn.py"
    script.write_text(STUBBORN)
    proc = RosProcess.python(script, *ignored, domain_id=None, log_path=tmp_path / "stubborn.log")
    proc.wait_for_output(r"^up", timeout=30)
    rc = proc.stop(sigint_timeout=1.0, sigterm_timeout=1.0, sigkill_timeout=5.0)
    if expected_signal == signal.SIGINT:
        assert rc != 0 and "KeyboardInterrupt" in proc.output(), proc.describe()
    else:
        assert rc == -expected_signal, proc.describe()
    assert not proc.running


def test_wait_for_output_reports_the_output_of_a_process_that_died(tmp_path):
    script = tmp_path / "dies.py"
    script.write_text("print('something went wrong: 42', flush=True)\nraise SystemExit(3)\n")
    proc = RosProcess.python(script, domain_id=None, log_path=tmp_path / "dies.log")
    with pytest.raises(AssertionError, match="something went wrong: 42"):
        proc.wait_for_output(r"never printed", timeout=30)
    assert proc.stop() == 3


def test_executable_path_names_the_missing_package():
    with pytest.raises(RuntimeError, match="no_such_package.*setup.sh"):
        executable_path("no_such_package", "node")


def test_a_process_without_a_log_path_logs_under_pytests_temp_dir(tmp_path_factory):
    """Tests left ~130 affine_nh_*.log files in /tmp per suite run (lifecycle processes started without a
    log path); they go under pytest's base temp now, which pytest prunes to the last 3 runs."""
    import tempfile
    proc = RosProcess([sys.executable, "-c", "print('logged')"], domain_id=None, name="no_log_path")
    try:
        assert proc.wait(30) == 0
        assert "logged" in proc.output()
    finally:
        proc.stop()
    base = tmp_path_factory.getbasetemp().resolve()
    assert base in proc.log_path.resolve().parents, proc.log_path
    assert proc.log_path.resolve().parent != Path(tempfile.gettempdir()).resolve(), proc.log_path


def test_a_clone_path_with_a_space_is_refused_by_the_build_naming_it(tmp_path):
    """colcon's local_setup.bash splits the install path at a blank: the first run_sim.sh built for 2 min, then
    a ModuleNotFoundError traceback and 'setup.sh failed' (issue 10 trial 4, N-20). The build step now refuses
    such a path (exit 2) saying so; the offline tools still run there. (.venv is the one of this checkout.)"""
    clone = tmp_path / "sp ace" / "affine_nh"
    subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True, timeout=120)
    for script in ("setup.sh", "python_env.sh", "run_sim.sh"):   # the working tree's (what is tested)
        (clone / "scripts" / script).write_text((REPO / "scripts" / script).read_text())
    (clone / ".venv").symlink_to(REPO / ".venv")
    said = ("the clone's path '" + str(clone) + "' contains a space (or another blank), which colcon's generated "
            "setup scripts do not support")
    for argv in (["scripts/setup.sh"], ["scripts/run_sim.sh", "--duration", "1", "--out", str(tmp_path / "run")]):
        got = bash(" ".join(f"'{a}'" for a in ["bash", *argv]), cwd=clone)
        assert got.returncode == 2, got
        assert "setup.sh: " + said in got.stderr and "Traceback" not in got.stderr + got.stdout, got
    assert not (tmp_path / "run").exists()     # no empty run directory left (it would be refused next time)
    got = bash(f"bash scripts/simulate.sh --duration 0.5 --quiet --out '{tmp_path / 'sim'}'", cwd=clone)
    assert got.returncode == 0 and (tmp_path / "sim" / "summary.json").is_file(), got


def test_ctrl_c_during_the_first_setup_says_interrupted_not_a_pip_failure(tmp_path):
    """Ctrl-C of a fresh clone's first run_sim.sh during pip's install ended exit 1 with "pip failed: is the
    package index reachable?" and "setup.sh failed" (issue 10 trial 7, T-7): now 130 and one line each saying
    it was interrupted, in which step; nothing of the clone is left running. (The user's environment.)"""
    import time
    clone = tmp_path / "affine_nh"
    subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True, timeout=120)
    for script in ("setup.sh", "run_sim.sh"):   # the working tree's (what is tested)
        (clone / "scripts" / script).write_text((REPO / "scripts" / script).read_text())
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_DOMAIN_ID", "VIRTUAL_ENV")}
    out, err = tmp_path / "out.log", tmp_path / "err.log"
    proc = subprocess.Popen(["bash", "scripts/run_sim.sh", "--duration", "1", "--out", str(tmp_path / "run")],
                            cwd=clone, env=env, stdout=open(out, "wb"), stderr=open(err, "wb"),
                            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 180
        while "] pip: installing" not in out.read_text(errors="replace"):
            assert proc.poll() is None and time.monotonic() < deadline, out.read_text() + err.read_text()
            time.sleep(0.1)
        time.sleep(2.0)                            # pip at work
        os.killpg(proc.pid, signal.SIGINT)         # Ctrl-C: the terminal signals the whole group
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    said = err.read_text(errors="replace")
    assert rc == 130, said
    assert "[setup] interrupted (SIGINT) in step: pip: installing" in said, said
    assert said.rstrip().endswith("run_sim.sh: interrupted (SIGINT) during scripts/setup.sh; nothing was run"), said
    assert "pip failed" not in said and "FAILED" not in said and "Traceback" not in said, said
    assert not (tmp_path / "run").exists()
    time.sleep(1.0)
    left = subprocess.run(["pgrep", "-af", str(clone)], capture_output=True, text=True).stdout
    assert not left, left
