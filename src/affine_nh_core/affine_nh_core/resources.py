"""What a run needs, checked before it starts: RK4 substeps per control period, the number of samples
(and their ROS time stamps), and the memory of what holds the whole run, against the memory there is.

A rejection is a ConfigError naming the key to change (exit 2 in every entry point).  The bytes per
sample are measured peaks (docs/architecture.md, "Sizes of a run") with a margin.
"""
from __future__ import annotations

import os

from .errors import ConfigError

#: RK4 substeps in one control period (control period / run.integrator_dt) at most
MAX_SUBSTEPS_PER_PERIOD = 100_000
#: samples k at most: t_k = k Ts is exact in float64 up to 2^53
MAX_SAMPLES = 2 ** 53
#: ROS stamps are int64 nanoseconds
MAX_STAMP_NS = 2 ** 63 - 1
#: control periods of run.actuation_delay at most: the delay line holds one command per period (~120 B each)
MAX_DELAY_PERIODS = 1_000_000

#: peak bytes per control period of what keeps the whole run in memory (measured, see the docstring)
BYTES_PER_SAMPLE = {
    "offline": 1_000,     # simulate: Timeseries, figures, --bag (0.78 kB measured)
    "analysis": 10_000,   # analyze of a bag (run_sim's recorded runs): decoded messages, rows (8.1 kB)
    "batch": 200,         # run_batch: the reference evaluated over the run (80 B)
}
#: batch: peak bytes per parallel run (state, statistics, temporaries: 2.5 kB measured)
BATCH_BYTES_PER_RUN = 4_000


def available_memory_bytes() -> int | None:
    """MemAvailable of /proc/meminfo (what can be allocated without swapping), else the free pages
    (os.sysconf); None when neither is known."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024.0
    return f"{n:.3g} PiB"  # pragma: no cover


def memory_needed_bytes(config, holds: str, runs: int = 1) -> float:
    """Peak memory of `holds` ("offline", "analysis", "batch") for this configuration."""
    return float(BYTES_PER_SAMPLE[holds]) * float(config.samples) + (_batch_run_bytes(config) * runs
                                                                      if holds == "batch" else 0.0)


def _batch_run_bytes(config) -> float:
    """Per parallel run: state, statistics, temporaries, and |e1| of its final second."""
    return float(BATCH_BYTES_PER_RUN + 8 * max(1, round(config.run.control_rate_hz)))


def check_run_size(config, holds: str | None = None, runs: int = 1) -> None:
    """Raise ConfigError naming the key when the run cannot be done: too many substeps per period,
    samples or stamps out of range, or (when `holds` names what keeps the whole run in memory) more
    memory than there is.  holds=None: only the configuration's own limits (RunConfig.validate)."""
    run = config.run
    period = 1.0 / run.control_rate_hz
    if period < 1e-9:
        raise ConfigError("run.control_rate_hz", f"gives a period below 1 ns, the resolution of ROS time stamps: "
                                                 f"{run.control_rate_hz!r}")
    n_sub = period / run.integrator_dt
    if n_sub > MAX_SUBSTEPS_PER_PERIOD:
        raise ConfigError("run.integrator_dt", f"gives {n_sub:.4g} RK4 substeps per control period "
                                               f"(at most {MAX_SUBSTEPS_PER_PERIOD}): {run.integrator_dt!r}")
    if run.duration * 1e9 > MAX_STAMP_NS:
        raise ConfigError("run.duration", f"exceeds the range of ROS time stamps (int64 ns, "
                                          f"{MAX_STAMP_NS / 1e9:.4g} s): {run.duration!r}")
    if run.actuation_delay * run.control_rate_hz > MAX_DELAY_PERIODS:
        raise ConfigError("run.actuation_delay", f"is {run.actuation_delay * run.control_rate_hz:.4g} control periods "
                                                 f"at {run.control_rate_hz:g} Hz (at most {MAX_DELAY_PERIODS}: the "
                                                 f"delay line keeps every command in flight): {run.actuation_delay!r}")
    if config.samples > MAX_SAMPLES:
        raise ConfigError("run.duration", f"gives {config.samples:.4g} samples at {run.control_rate_hz:g} Hz "
                                          f"(at most 2^53): {run.duration!r}")
    if holds is None:
        return
    need = memory_needed_bytes(config, holds, runs)
    have = available_memory_bytes()
    if have is not None and need > have:
        what = {"offline": "the offline run", "analysis": "the analysis of the recorded bag",
                "batch": f"a batch of {runs} runs"}[holds]
        key = "runs" if holds == "batch" and _batch_run_bytes(config) * runs > need / 2 else "run.duration"
        raise ConfigError(key, f"{run.duration:g} s at {run.control_rate_hz:g} Hz ({config.samples} "
                                          f"samples) needs about {_size(need)} of memory for {what}, and "
                                          f"{_size(have)} is available; shorten run.duration, lower "
                                          f"run.control_rate_hz" + (" or run fewer at once" if holds == "batch" else ""))
