"""Real-time scheduling of a node process (affine_nh_ros.scheduling.apply_scheduling), read back from /proc.

Under SCHED_FIFO a thread runs until it blocks. Fast DDS's writer thread busy-looped re-sending to a
recorder that fell behind; at the executor's priority, pinned to the executor's CPU, it starved the
executor for good (the node stopped publishing and ignored SIGTERM: a fresh-clone CI run left a node
behind). The executor's thread therefore runs one priority above the DDS threads, and the signal thread
(it arms the exit deadline) one above the executor's.
"""
from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from helpers import RosProcess

pytestmark = pytest.mark.ros


def _fifo_permitted() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (OSError, AttributeError):
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def _threads(pid: int) -> dict[int, tuple[str, int, int, set[int]]]:
    """tid -> (name, policy, rt priority, CPUs) of each thread of pid."""
    threads = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        threads[int(task.name)] = ((task / "comm").read_text().strip(), int(fields[38]), int(fields[37]),
                                   os.sched_getaffinity(int(task.name)))
    return threads


@pytest.mark.skipif(not _fifo_permitted(), reason="SCHED_FIFO not permitted here (root or CAP_SYS_NICE)")
def test_the_python_threads_run_above_the_dds_threads(ros_domain, tmp_path):
    node = RosProcess.ros_run("affine_nh_controller", "trajectory_node", "--ros-args", "-p", "mode:=realtime",
                              "-p", "realtime_priority:=30", "-p", "cpu_affinity:=0", domain_id=ros_domain,
                              log_path=tmp_path / "trajectory_node.log")
    with node:
        node.wait_for_output(r"scheduling: SCHED_FIFO priority 30 \(DDS threads 29, signal thread 31\), "
                             r"CPUs \[0\]", 60)
        threads = _threads(node.pid)
        main, dds = threads[node.pid], [t for t in threads.values() if t[0].startswith("dds.")]
        assert main[1:] == (os.SCHED_FIFO, 30, {0}), threads
        assert dds and all(t[1:] == (os.SCHED_FIFO, 29, {0}) for t in dds), threads
        assert [t[1:] for t in threads.values() if t[2] == 31] == [(os.SCHED_FIFO, 31, {0})], threads   # signals'
        assert all(t[1] == os.SCHED_FIFO and t[2] in (29, 30, 31) for t in threads.values()), threads
        os.kill(node.pid, signal.SIGTERM)
        assert node.wait(30) == 0, node.output()


def test_a_cpu_the_process_may_not_use_is_refused_exit_2(ros_domain, tmp_path):
    """cpu_affinity:=99 on a machine without CPU 99 was dropped with a log-only warning and the run said
    'run complete' (issue 10 trial 6, N-6): a setting that can never work is bad input."""
    cpu = max(os.sched_getaffinity(0)) + 1
    node = RosProcess.ros_run("affine_nh_controller", "trajectory_node", "--ros-args", "-p", f"cpu_affinity:={cpu}",
                              domain_id=ros_domain, log_path=tmp_path / "trajectory_node.log")
    with node:
        assert node.wait(60) == 2, node.output()
    assert f"parameter cpu_affinity: CPU {cpu} is not one this process may run on (available: " in node.output(), \
        node.output()
    assert "Traceback" not in node.output(), node.output()
