"""Real-time scheduling of a node's process and wall-clock phase alignment of its timers."""
from __future__ import annotations

import os
import threading
import time
from typing import Callable

from affine_nh_core import schema
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from .parameters import StartupError, declare_node_parameter, require_registered


def apply_scheduling(node: Node) -> None:
    """Optional real-time scheduling of the node's process: parameters realtime_priority and cpu_affinity.

    realtime_priority > 0 puts every thread of the process under SCHED_FIFO, so the control loop
    preempts ordinary processes on a busy machine (the kernel still leaves them 5% of each CPU,
    sched_rt_runtime_us): the calling (executor's) thread at that priority, the DDS middleware's own
    threads one below (dds_priority), the other Python threads (the signal thread, which arms the exit
    deadline) one above. A SCHED_FIFO thread runs until it blocks, and a DDS thread can busy-loop
    (Fast DDS's writer thread re-sending to a reader that fell behind): at the executor's priority on
    the same CPU it starved the executor for good, the node stopped publishing and ignored SIGTERM. cpu_affinity ("1", "0,1") pins the threads to those
    CPUs. Both need the permission (root or CAP_SYS_NICE); without it the node says so once and runs
    with normal scheduling. 0 and "" (the defaults) change nothing.
    """
    priority = declare_node_parameter(node, "realtime_priority")   # default, range: affine_nh_core/parameters.yaml
    # dynamically typed: -p cpu_affinity:=1 arrives as an integer, -p cpu_affinity:=0,1 as a string
    require_registered(node, "cpu_affinity")
    affinity = str(node.declare_parameter("cpu_affinity", "", ParameterDescriptor(
        description=schema.node_entries()["cpu_affinity"].describe(), read_only=True,
        dynamic_typing=True)).value)
    try:
        cpus = parse_cpu_affinity(affinity)
    except ValueError as exc:
        raise StartupError(f"parameter cpu_affinity: {exc}") from None
    if not priority and not cpus:
        return
    done = []
    executor = threading.get_native_id()
    python_threads = {t.native_id for t in threading.enumerate()}
    try:
        for tid in (int(t) for t in os.listdir("/proc/self/task")):
            if cpus:
                os.sched_setaffinity(tid, cpus)
            if priority:
                own = priority if tid == executor else min(99, priority + 1) if tid in python_threads \
                    else dds_priority(priority)
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(own))
    except (OSError, AttributeError) as exc:
        node.get_logger().warning(f"realtime_priority={priority} cpu_affinity={affinity!r} not applied "
                                  f"({exc}): running with normal scheduling")
        return
    if priority:
        done.append(f"SCHED_FIFO priority {priority} (DDS threads {dds_priority(priority)}, signal thread "
                    f"{min(99, priority + 1)})")
    if cpus:
        done.append(f"CPUs {sorted(cpus)}")
    node.get_logger().info(f"scheduling: {', '.join(done)}")


def parse_cpu_affinity(text: str) -> set[int]:
    """The CPUs of a cpu_affinity value ('1', '0,1'; '' = none), each one this process may run on."""
    try:
        cpus = {int(c) for c in text.split(",") if c.strip()}
    except ValueError:
        raise ValueError(f"expected CPU numbers like '0,1', got {text!r}") from None
    available = os.sched_getaffinity(0)
    missing = sorted(cpus - available)
    if missing:
        raise ValueError(f"CPU {', '.join(map(str, missing))} is not one this process may run on "
                         f"(available: {','.join(map(str, sorted(available)))})")
    return cpus


def dds_priority(priority: int) -> int:
    """The SCHED_FIFO priority of the middleware's threads under realtime_priority: one below (at least 1)."""
    return max(1, priority - 1)


def sleep_until_phase(period_ns: int, phase_ns: int, clock_ns: Callable[[], int] = time.time_ns,
                      margin_ns: int = 200_000) -> int:
    """Sleep until the next wall-clock instant t with t = phase (mod period); return t in ns.

    A timer created right after this fires at t + period, t + 2 period, ... so timers of
    different processes created this way keep a fixed phase to each other (the plant's samples
    at phase 0, the controller at a fraction of the period after them).
    """
    now = clock_ns()
    target = now - (now % period_ns) + phase_ns % period_ns
    while target < now + margin_ns:
        target += period_ns
    delay = target - clock_ns()
    if delay > 0:
        time.sleep(delay / 1e9)
    return target
