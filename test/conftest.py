"""Shared fixtures of the affine_nh test suite.

- `ros_domain`: a ROS_DOMAIN_ID in 50-101 that no other running test process holds (an fcntl
  lock on /tmp/affine_nh_domains/<id>.lock for the duration of the test), set in this process's
  environment (so an in-process rclpy.init() uses it) and in every process started through
  `ros_process`. Discovery is limited to localhost.
- `ros_process`: a factory that starts a ROS executable the way `ros2 run` resolves it, or a
  Python script, as a real subprocess in the test's domain; stops them all at teardown and prints
  their output when the test failed. See test/helpers.py.
- `affine_nh_core` is importable even without a build: src/affine_nh_core goes on sys.path only
  when the installed package does not import.
"""

from __future__ import annotations

import errno
import fcntl
import os
import random
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
TEST_DIR = Path(__file__).resolve().parent
DOMAIN_LOCK_DIR = Path("/tmp/affine_nh_domains")
DOMAIN_RANGE = range(50, 102)  # Fast DDS ports of domains above 101 fall into Linux's ephemeral port range

if str(TEST_DIR) not in sys.path:
    sys.path.insert(0, str(TEST_DIR))  # `from helpers import RosProcess` from any test directory

try:
    import affine_nh_core  # noqa: F401  (the colcon-built package, via scripts/env.sh)
except ImportError:
    sys.path.insert(0, str(REPO_ROOT / "src" / "affine_nh_core"))

from helpers import RosProcess  # noqa: E402

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_PYTHON_CHECK_FIELDS", "1")  # as scripts/env.sh: message setters check types


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "ros: needs the built ROS workspace (source scripts/env.sh)")


def _acquire_domain() -> tuple[int, int]:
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


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> int:
    """A ROS_DOMAIN_ID (50-101) held by this test alone; also set in os.environ for the test."""
    domain_id, fd = _acquire_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        yield domain_id
    finally:
        os.close(fd)  # releases the lock


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call):
    outcome = yield
    report = outcome.get_result()
    setattr(item, f"rep_{report.when}", report)


@pytest.fixture
def ros_process(request: pytest.FixtureRequest, ros_domain: int, tmp_path: Path):
    """Factory: `ros_process("pkg", "exe", *args)` or `ros_process.python(script, *args)`.

    Every process runs in the test's `ros_domain`, logs to tmp_path/<name>.log, and is stopped
    (SIGINT, SIGTERM, SIGKILL) at teardown; on failure their output is printed with the report.
    """
    started: list[RosProcess] = []

    def _log_path(name: str) -> Path:
        path = tmp_path / f"{name}.log"
        i = 1
        while path.exists():
            i += 1
            path = tmp_path / f"{name}.{i}.log"
        return path

    def run(package: str, executable: str, *args: str, env=None) -> RosProcess:
        proc = RosProcess.ros_run(package, executable, *args, domain_id=ros_domain, env=env,
                                  log_path=_log_path(executable))
        started.append(proc)
        return proc

    def python(script, *args: str, env=None) -> RosProcess:
        proc = RosProcess.python(script, *args, domain_id=ros_domain, env=env,
                                 log_path=_log_path(Path(script).stem))
        started.append(proc)
        return proc

    run.python = python
    run.processes = started
    try:
        yield run
    finally:
        for proc in reversed(started):
            try:
                proc.stop()
            except Exception as exc:  # keep stopping the others
                print(f"could not stop {proc.name}: {exc}")
        failed = any(getattr(getattr(request.node, f"rep_{w}", None), "failed", False)
                     for w in ("setup", "call"))
        if failed:
            for proc in started:
                print(proc.describe())
