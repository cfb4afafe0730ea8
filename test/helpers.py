"""Start ROS executables as real subprocesses (the way `ros2 run` resolves them) and stop them cleanly.

    from helpers import RosProcess, executable_path

    proc = RosProcess.ros_run("affine_nh_sim", "plant_node", "--ros-args", "-p", "mode:=lockstep",
                              domain_id=ros_domain, log_path=tmp_path / "plant.log")
    proc.wait_for_output(r"ready", timeout=20)
    ...
    proc.stop()                      # SIGINT, then SIGTERM, then SIGKILL, each with a timeout
    print(proc.output())             # everything it wrote to stdout and stderr

The `ros_process` fixture of conftest.py wraps this: it passes the test's `ros_domain`, stops every
process it started at teardown and prints their output when the test failed.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Iterable, Mapping, Sequence


DOMAIN_LOCK_DIR = Path("/tmp/affine_nh_domains")
#: where a RosProcess started without a log_path logs: set by conftest.py to a directory of pytest's
#: (its base temp, of which pytest keeps the last 3 runs); None outside pytest (the system's temp dir)
LOG_DIR: Path | None = None
DOMAIN_RANGE = range(50, 102)  # Fast DDS ports of domains above 101 fall into Linux's ephemeral port range


def acquire_domain() -> tuple[int, int]:
    """Lock a free domain id; returns (domain_id, fd). The lock dies with the fd (or the process)."""
    DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
    try:
        os.chmod(DOMAIN_LOCK_DIR, 0o1777)  # shared by every user's test runs
    except PermissionError:
        pass
    ids = list(DOMAIN_RANGE)
    start = random.SystemRandom().randrange(len(ids))  # spread out, so ids are rarely reused at once
    for domain_id in ids[start:] + ids[:start]:
        path = DOMAIN_LOCK_DIR / f"{domain_id}.lock"
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except PermissionError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                continue
            raise
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        return domain_id, fd
    raise RuntimeError(f"all ROS domains {DOMAIN_RANGE.start}-{DOMAIN_RANGE.stop - 1} are locked "
                       f"by running tests (lock files in {DOMAIN_LOCK_DIR})")

_PR_SET_PDEATHSIG = 1


def executable_path(package: str, executable: str) -> Path:
    """`<ament index prefix of package>/lib/<package>/<executable>`, what `ros2 run` executes."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError as exc:
        raise RuntimeError(
            f"package {package!r} is not in the ament index (AMENT_PREFIX_PATH="
            f"{os.environ.get('AMENT_PREFIX_PATH', '')!r}); run scripts/setup.sh and source scripts/env.sh"
        ) from exc
    path = Path(prefix) / "lib" / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        available = sorted(p.name for p in (Path(prefix) / "lib" / package).glob("*")) if (
            Path(prefix) / "lib" / package).is_dir() else []
        raise RuntimeError(f"no executable {executable!r} in {path.parent} (found: {available}); "
                           "is it declared in setup.py entry_points and was scripts/setup.sh run since?")
    return path


def ros_environment(domain_id: int | None, extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """The current environment with the ROS domain, localhost-only discovery and unbuffered output."""
    env = dict(os.environ)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "0")
    if extra:
        env.update(extra)
    return env


def _die_with_parent() -> None:  # runs in the child between fork and exec
    os.setsid()  # own process group: signals reach its children too, and not pytest's Ctrl-C
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)  # no orphan keeps a test domain busy
    except Exception:
        pass


class RosProcess:
    """A running subprocess whose merged stdout/stderr goes to a log file (no pipe to fill up)."""

    def __init__(self, argv: Sequence[str | os.PathLike], *, domain_id: int | None,
                 env: Mapping[str, str] | None = None, log_path: str | os.PathLike | None = None,
                 name: str | None = None, cwd: str | os.PathLike | None = None) -> None:
        self.argv = [str(a) for a in argv]
        self.name = name or Path(self.argv[0]).name
        self.domain_id = domain_id
        if log_path is None:
            fd, log_path = tempfile.mkstemp(prefix=f"affine_nh_{self.name}_", suffix=".log", dir=LOG_DIR)
            os.close(fd)
        self.log_path = Path(log_path)
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "wb")
        self.returncode: int | None = None
        self.popen = subprocess.Popen(
            self.argv, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT,
            env=ros_environment(domain_id, env), cwd=cwd, preexec_fn=_die_with_parent,
        )
        self.pid = self.popen.pid

    # -- constructors ---------------------------------------------------------------------------
    @classmethod
    def ros_run(cls, package: str, executable: str, *args: str, domain_id: int | None,
                **kwargs) -> "RosProcess":
        """Like `ros2 run package executable args...`."""
        kwargs.setdefault("name", executable)
        return cls([executable_path(package, executable), *args], domain_id=domain_id, **kwargs)

    @classmethod
    def python(cls, script: str | os.PathLike, *args: str, domain_id: int | None,
               **kwargs) -> "RosProcess":
        """Run a Python script with this interpreter (for test-side publisher/subscriber processes)."""
        kwargs.setdefault("name", Path(script).stem)
        return cls([sys.executable, str(script), *args], domain_id=domain_id, **kwargs)

    # -- state ----------------------------------------------------------------------------------
    def poll(self) -> int | None:
        if self.returncode is None:
            self.returncode = self.popen.poll()
        return self.returncode

    @property
    def running(self) -> bool:
        return self.poll() is None

    def output(self) -> str:
        """Everything the process has written so far (stdout and stderr interleaved)."""
        try:
            self._log.flush()
        except ValueError:
            pass
        return self.log_path.read_bytes().decode("utf-8", errors="replace")

    def describe(self) -> str:
        """A block for failure messages: command, domain, exit code and the whole output."""
        return (f"--- {self.name} (pid {self.pid}, ROS_DOMAIN_ID={self.domain_id}, "
                f"exit code {self.poll()}) ---\n$ {' '.join(self.argv)}\n{self.output()}"
                f"--- end of {self.name} ---")

    def wait_for_output(self, pattern: str, timeout: float) -> re.Match:
        """Wait until the output matches the regex `pattern`; fail with the output if it never does."""
        regex = re.compile(pattern, re.MULTILINE)
        deadline = time.monotonic() + timeout
        while True:
            match = regex.search(self.output())
            if match:
                return match
            if not self.running:
                raise AssertionError(f"{self.name} exited before printing /{pattern}/:\n{self.describe()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"{self.name} did not print /{pattern}/ within {timeout} s:\n"
                                     f"{self.describe()}")
            time.sleep(0.05)

    def wait(self, timeout: float) -> int:
        """Wait for the process to exit on its own; fail with its output if it does not."""
        try:
            self.returncode = self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{self.name} still running after {timeout} s:\n{self.describe()}") from None
        return self.returncode

    # -- stopping -------------------------------------------------------------------------------
    def _signal(self, sig: int) -> None:
        try:
            os.killpg(self.pid, sig)
        except (ProcessLookupError, PermissionError):
            try:
                self.popen.send_signal(sig)
            except ProcessLookupError:
                pass

    def stop(self, sigint_timeout: float = 10.0, sigterm_timeout: float = 5.0,
             sigkill_timeout: float = 5.0) -> int:
        """SIGINT (rclpy's clean shutdown), then SIGTERM, then SIGKILL; returns the exit code."""
        for sig, timeout in ((signal.SIGINT, sigint_timeout), (signal.SIGTERM, sigterm_timeout),
                             (signal.SIGKILL, sigkill_timeout)):
            if self.poll() is not None:
                break
            self._signal(sig)
            try:
                self.returncode = self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                continue
        if self.poll() is None:
            raise RuntimeError(f"{self.name} (pid {self.pid}) survived SIGKILL")
        self._signal(signal.SIGKILL)  # leftovers in its process group, if any
        try:
            self._log.close()
        except Exception:
            pass
        return self.returncode

    def __enter__(self) -> "RosProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


#: the suite's managed (lifecycle) nodes: started by hand, a test drives them (configure, activate)
MANAGED_EXECUTABLES = ("controller_node", "vehicle_bridge")


def lifecycle_target(executable: str, args: Sequence[str]) -> str:
    """/NS/NAME of a managed node started with `args` (the remappings __ns:= and __node:= honoured)."""
    namespace, name = "/affine_nh", executable
    for arg in args:
        if arg.startswith("__ns:="):
            namespace = arg.split(":=", 1)[1]
        elif arg.startswith(("__node:=", "__name:=")):
            name = arg.split(":=", 1)[1]
    return f"{namespace.rstrip('/')}/{name}"


def lifecycle_process(target: str, *commands: str, domain_id: int | None, timeout: float = 60.0,
                      **kwargs) -> RosProcess:
    """`python -m affine_nh_ros.lifecycle TARGET COMMAND...` as a process (what run_sim.sh runs): it waits
    for the node, prints one line (`controller_node: configure -> inactive, activate -> active`), exits
    0, or 1 naming the refused transition."""
    kwargs.setdefault("name", f"lifecycle_{target.rsplit('/', 1)[-1]}")
    return RosProcess([sys.executable, "-m", "affine_nh_ros.lifecycle", "--timeout", f"{timeout:g}", target,
                       *commands], domain_id=domain_id, **kwargs)


def stop_all(processes: Iterable[RosProcess]) -> None:
    """Stop processes in reverse start order, ignoring any that have already exited."""
    for proc in reversed(list(processes)):
        proc.stop()


def marked_processes(marker: str) -> list[tuple[int, str]]:
    """(pid, command line) of every live process whose environment holds `marker`."""
    found = []
    needle = f"AFFINE_NH_TEST_MARKER={marker}".encode()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if needle not in (entry / "environ").read_bytes():
                continue
            stat = (entry / "stat").read_text()
            if stat.rsplit(")", 1)[1].split()[0] == "Z":
                continue
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, IndexError):
            continue
        found.append((int(entry.name), cmdline))
    return found


def assert_no_orphans(marker: str, log: Path) -> None:
    """No live process carries `marker` (any found is killed, then the test fails showing `log`)."""
    deadline = time.monotonic() + 2.0          # processes being reaped right now
    while marked_processes(marker) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = marked_processes(marker)
    for pid, _ in left:                        # never leave them running for the next test
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert not left, f"processes left behind: {left}\n{log.read_text(errors='replace')}"


def short_lease_profile(directory: Path, lease_s: int = 2) -> Path:
    """A Fast DDS profiles file: the project's (config/fastdds_profiles.xml) plus a participant lease of
    lease_s s (announced every lease_s / 4 s), so a test need not stop a process for the default 20 s to
    have the others drop it. Point FASTDDS_DEFAULT_PROFILES_FILE (which takes precedence) at it."""
    project = (Path(__file__).resolve().parents[1] / "config" / "fastdds_profiles.xml").read_text()
    announce_ns = lease_s * 250_000_000
    participant = (
        '  <participant profile_name="affine_nh_short_lease" is_default_profile="true"><rtps><builtin>'
        f'<discovery_config><leaseDuration><sec>{lease_s}</sec></leaseDuration><leaseAnnouncement>'
        f'<sec>{announce_ns // 1_000_000_000}</sec><nanosec>{announce_ns % 1_000_000_000}</nanosec>'
        '</leaseAnnouncement></discovery_config></builtin></rtps></participant>\n')
    path = Path(directory) / "fastdds_short_lease.xml"
    path.write_text(project.replace("</profiles>", participant + "</profiles>"))
    return path


def run_script(tmp_path: Path, name: str, *args: str, timeout: float = 60) -> tuple[int, str]:
    """scripts/NAME ARGS as a user runs it (no ROS_DOMAIN_ID, in tmp_path): (returncode, stderr); asserts no
    traceback and that nothing it started is left running."""
    import uuid
    marker = uuid.uuid4().hex
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["AFFINE_NH_TEST_MARKER"] = marker
    repo = Path(__file__).resolve().parents[1]
    proc = subprocess.run(["bash", str(repo / "scripts" / name), *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=tmp_path)
    log = tmp_path / f"{name}.{marker}.log"
    log.write_text(proc.stderr)
    assert_no_orphans(marker, log)
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc.returncode, proc.stderr

def out_lock_env(tmp_path: Path) -> dict[str, str]:
    """The user's environment (no ROS_DOMAIN_ID), its out-dir locks in tmp_path (nothing left behind)."""
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["AFFINE_NH_DOMAIN_DIR"] = str(tmp_path / "locks")
    return env


def hold_out_lock(out: Path, env: dict, holder: str) -> subprocess.Popen:
    """Hold --out's lock as run_sim.sh does (flock on out-<sha1 of `realpath -m`>.lock); returns once held."""
    script = ('d="$AFFINE_NH_DOMAIN_DIR"; mkdir -p "$d"; f="$d/out-$(realpath -m -- "$1" | sha1sum | cut -c1-16).lock"; '
              'exec 9>>"$f"; flock -n 9 || exit 3; printf "%s\\n" "$2" >"$f"; echo held; exec sleep 60')
    proc = subprocess.Popen(["bash", "-c", script, "hold", str(out), holder], env=env, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "held\n", proc.poll()
    return proc


def run_with_out_lock_held(argv: list[str], out: Path, env: dict, holder: str,
                           timeout: float = 300) -> subprocess.CompletedProcess:
    """Run argv (text output captured) while --out's lock is held as `holder` (another run) would hold it."""
    proc = hold_out_lock(out, env, holder)
    try:
        return subprocess.run(argv, capture_output=True, text=True, timeout=timeout, env=env)
    finally:
        proc.kill()
        proc.wait()

