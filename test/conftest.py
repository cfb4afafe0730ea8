"""Shared fixtures of the affine_nh test suite.

- `ros_domain`: a ROS_DOMAIN_ID in 50-101 that no other running test process holds (an fcntl
  lock on /tmp/affine_nh_domains/<id>.lock for the duration of the test), set in this process's
  environment (so an in-process rclpy.init() uses it) and in every process started through
  `ros_process`. Discovery is limited to localhost.
- `ros_process`: a factory that starts a ROS executable the way `ros2 run` resolves it, or a
  Python script, as a real subprocess in the test's domain; stops them all at teardown and prints
  their output when the test failed. See test/helpers.py.
- `affine_nh_core` and `affine_nh_offline` are importable even without a build: their src/ trees go
  on sys.path only when the installed package does not import.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
TEST_DIR = Path(__file__).resolve().parent

if str(TEST_DIR) not in sys.path:
    sys.path.insert(0, str(TEST_DIR))  # `from helpers import RosProcess` from any test directory

for _package in ("affine_nh_core", "affine_nh_offline"):
    try:
        __import__(_package)  # the colcon-built package, via scripts/env.sh
    except ImportError:
        sys.path.insert(0, str(REPO_ROOT / "src" / _package))

from helpers import MANAGED_EXECUTABLES, RosProcess, acquire_domain, lifecycle_process, lifecycle_target  # noqa: E402

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_PYTHON_CHECK_FIELDS", "1")  # as scripts/env.sh: message setters check types


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "ros: needs the built ROS workspace (source scripts/env.sh)")


@pytest.fixture(scope="session", autouse=True)
def _process_logs_under_pytest(tmp_path_factory: pytest.TempPathFactory):
    """Logs of processes started without a log path go under pytest's temp dir, not loose into /tmp."""
    import helpers
    helpers.LOG_DIR = tmp_path_factory.mktemp("process_logs")
    yield
    helpers.LOG_DIR = None


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> int:
    """A ROS_DOMAIN_ID (50-101) held by this test alone; also set in os.environ for the test."""
    domain_id, fd = acquire_domain()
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

    A managed node (controller_node, vehicle_bridge) is driven to active by a lifecycle process
    started beside it (as scripts/run_sim.sh does), unless `activate=False`.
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

    def run(package: str, executable: str, *args: str, env=None, activate: bool = True) -> RosProcess:
        proc = RosProcess.ros_run(package, executable, *args, domain_id=ros_domain, env=env,
                                  log_path=_log_path(executable))
        started.append(proc)
        if activate and executable in MANAGED_EXECUTABLES:   # a managed node: configure, then activate it
            target = lifecycle_target(executable, args)
            started.append(lifecycle_process(target, "configure", "activate", domain_id=ros_domain, env=env,
                                             log_path=_log_path(f"lifecycle_{executable}")))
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
