"""Fault scenarios of the node suite across separate network hosts (namespaces, scripts/hosts.sh).

The plant runs on host `plant`, controller and trajectory on host `ctrl` (realtime, 1 kHz); a
recorder on `ctrl` records everything the controller side sees, one on `plant` the commands and
states there. A scenario runs `pre` s, applies its fault for `outage` s, then runs `post` s;
every figure comes from those bags and the nodes' logs (wall-clock stamps; one machine, one clock):

    partition        the plant's link down (ip link): controller and plant cut off from each other
    controller_kill  SIGKILL of controller_node, a new one started `outage` s later; it stays
                     unconfigured (no command) for UNACTIVATED_WAIT s, then is configured and activated
    plant_kill       SIGKILL of plant_node, a new one started `outage` s later (it restarts at q0)
    rate_limit       tc tbf at `rate` on the plant's link for `outage` s
    recorder_partition  a third recorder on host `rec`, its link down for `outage` s
    recorder_restart the recorder on `rec` stopped (SIGTERM) and started again with the same output

test/network/test_faults.py asserts what a user relies on; scripts/bench_faults.sh prints the table.
"""
from __future__ import annotations

import json
import math
import os
import re
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

TEST_DIR = Path(__file__).resolve().parents[1]
for _p in (TEST_DIR, TEST_DIR / "network"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from netns_hosts import NetHosts, namespaces  # noqa: E402

NS = "/affine_nh"
LOOP_RATE_HZ = 200.0          # the loop of the fault scenarios (see FAULTS in docs/deployment.md)
STATE_TIMEOUT = 0.05          # controller_node's default
COMMAND_TIMEOUT = 0.1         # plant_node's default
STATUS_OK, STATUS_STALE_STATE = 0, 2
# longer than any scenario (the plant ends there); trajectory_node precomputes every sample of it at start
RUN_DURATION = 120.0
#: s a restarted controller is left unconfigured before it is activated (it must not command meanwhile)
UNACTIVATED_WAIT = 1.0
LOG_LINE = re.compile(r"^\[(\w+)\] \[(\d+\.\d+)\] \[[^\]]+\]: (.*)$", re.MULTILINE)


@dataclass
class Windows:
    pre: float     # s of normal running before the fault
    post: float    # s after it


SHORT = Windows(pre=3.0, post=6.0)     # the tests (CI)
FULL = Windows(pre=5.0, post=12.0)     # scripts/bench_faults.sh


def log_times(text: str, pattern: str) -> list[float]:
    """Wall times (s) of the ROS log lines whose message matches `pattern`."""
    regex = re.compile(pattern)
    return [float(m.group(2)) for m in LOG_LINE.finditer(text) if regex.search(m.group(3))]


def read_bag(path: Path, topics) -> dict[str, list]:
    """topic -> [(log_time ns, decoded message)] of a finished bag."""
    from affine_nh_bag.bagfile import BagReader
    out: dict[str, list] = {t: [] for t in topics}
    for topic, log_ns, _, msg in BagReader(path).messages(topics=topics, decode=True):
        out[topic].append((log_ns, msg))
    return out


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


@dataclass
class Run:
    """One scenario: the hosts, the processes on them, and the instants of the fault."""
    workdir: Path
    domain_id: int
    host_names: tuple = ("plant", "ctrl")
    rate_hz: float = LOOP_RATE_HZ
    state_timeout: float = STATE_TIMEOUT
    fifo: bool = True          # the loop's nodes under SCHED_FIFO (run_sim.sh's realtime default)
    hosts: NetHosts = None
    procs: dict = field(default_factory=dict)
    t_fault: float = 0.0       # wall s: the fault applied (link down, kill, rate on)
    t_clear: float = 0.0       # wall s: the fault removed (link up, restart, rate off)
    t_activate: float = 0.0    # wall s: controller_kill, the restarted controller is told to configure and activate

    def __enter__(self) -> "Run":
        self.hosts = NetHosts(*self.host_names).__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.hosts.close()

    def log(self, name: str) -> Path:
        n, path = 1, self.workdir / f"{name}.log"
        while path.exists():
            n += 1
            path = self.workdir / f"{name}.{n}.log"
        return path

    def start(self, key: str, host: str, package: str, executable: str, *params: str):
        proc = self.hosts.ros_run(host, package, executable, "--ros-args", *params, domain_id=self.domain_id,
                                  log_path=self.log(key), name=key)
        self.procs[key] = proc
        return proc

    def start_recorder(self, key: str, host: str, output: Path, *params: str):
        proc = self.start(key, host, "affine_nh_bag_nodes", "recorder_node", "-p", f"output:={output}", *params)
        proc.wait_for_output(r"recording to", 30)
        return proc

    def start_controller(self, activate: bool = True):
        proc = self.start("controller", "ctrl", "affine_nh_controller", "controller_node", *self.loop_params(80),
                          "-p", f"state_timeout:={self.state_timeout}")
        if activate:
            self.activate_controller()
        return proc

    def activate_controller(self) -> None:
        """configure, then activate the controller (a managed node), as scripts/run_sim.sh does, from its host."""
        proc = self.hosts.run("ctrl", [sys.executable, "-m", "affine_nh_ros.lifecycle", "--timeout", "60",
                                       f"{NS}/controller_node", "configure", "activate"],
                              domain_id=self.domain_id, name="lifecycle", log_path=self.log("lifecycle"))
        if proc.wait(90) != 0:
            raise AssertionError(f"the controller could not be activated:\n{proc.describe()}")

    def start_plant(self, wait_for_recorder: bool = False):
        return self.start("plant", "plant", "affine_nh_sim", "plant_node", *self.loop_params(80),
                          "-p", f"wait_for_recorder:={str(wait_for_recorder).lower()}")

    def loop_params(self, priority: int = 70) -> list[str]:
        """Realtime at rate_hz; with fifo under SCHED_FIFO, as scripts/run_sim.sh runs a realtime loop."""
        return ["-p", "mode:=realtime", "-p", f"run.duration:={RUN_DURATION}", "-p", f"run.control_rate_hz:={self.rate_hz}",
                "-p", f"realtime_priority:={priority if self.fifo else 0}"]

    def start_loop(self, recorders: dict[str, str]) -> None:
        """Recorders (key -> host), controller, trajectory, then the plant; returns once the plant runs
        and the controller reports. The measuring recorders take only the topics the figures need
        (less load at 1 kHz): 'ctrl_rec' status, commands and states, 'plant_rec' commands and states;
        'rec' (a recorder under test) the whole suite."""
        topics = {"ctrl_rec": ["controller_status", "control_input", "state"], "plant_rec": ["control_input", "state"]}
        for key, host in recorders.items():
            params = (["-p", "topics:=[" + ", ".join(f"'{NS}/{t}'" for t in topics[key]) + "]"] if key in topics
                      else ["-p", "suite:=true"])
            self.start_recorder(key, host, self.workdir / f"bag_{key}", *params, "-p", "if_exists:=new")
        self.start_controller()
        self.start("trajectory", "ctrl", "affine_nh_controller", "trajectory_node", *self.loop_params(70))
        plant = self.start_plant(wait_for_recorder="rec" in recorders)
        plant.wait_for_output(r"controller found: running", 90)
        self.procs["controller"].wait_for_output(r"\|e1\| =", 60)

    def kill(self, key: str) -> None:
        proc = self.procs[key]
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)

    def stop(self, key: str, sig: int = signal.SIGINT) -> int:
        proc = self.procs[key]
        if sig != signal.SIGINT:
            os.killpg(proc.pid, sig)
        return proc.stop()

    def stop_all(self) -> None:
        """The nodes first, then the recorders (SIGINT finalises their bags)."""
        for key in ("plant", "controller", "trajectory"):
            if key in self.procs:
                self.procs[key].stop()
        for key, proc in self.procs.items():
            if key.endswith("rec"):
                rc = proc.stop()
                assert rc == 0, f"recorder {key} exited {rc}:\n{proc.describe()}"


# ---- analysis ----------------------------------------------------------------------------------
def control_figures(run: Run, bag: Path, after_ns: int = 0) -> dict:
    """Controller-side figures around the fault from the controller host's bag."""
    data = read_bag(bag, [f"{NS}/controller_status", f"{NS}/control_input", f"{NS}/state"])
    statuses = [m for _, m in data[f"{NS}/controller_status"] if stamp_ns(m.header.stamp) >= after_ns]
    t = np.array([stamp_ns(m.header.stamp) for m in statuses]) * 1e-9
    code = np.array([m.status for m in statuses])
    e1 = np.array([np.linalg.norm(m.e1) if len(m.e1) else np.nan for m in statuses])
    tau = np.array([np.linalg.norm(m.tau) if len(m.tau) else np.nan for m in statuses])
    theta = np.array([m.theta_hat for m in statuses])
    age = np.array([m.state_age for m in statuses])
    seq = np.array([m.sequence for m in statuses])
    commands = [m for _, m in data[f"{NS}/control_input"]]
    f = {"statuses": len(statuses)}
    from affine_nh_bag.bagfile import BagReader
    lost = {t["name"]: t["lost"] for t in BagReader(bag).info()["topics"]}
    # the controller host's own topics: anything lost there means the measurement is incomplete
    f["measure_lost"] = lost.get(f"{NS}/controller_status", 0) + lost.get(f"{NS}/control_input", 0)
    f["all_tau_finite"] = bool(all(np.all(np.isfinite(np.asarray(m.tau))) for m in commands))
    f["commands_sent"] = len(commands)
    # every stale period's command (same stamp as its status) must be tau = 0
    tau_at = {stamp_ns(m.header.stamp): np.asarray(m.tau) for m in commands}
    stale_stamps = [stamp_ns(m.header.stamp) for m in statuses if m.status == STATUS_STALE_STATE]
    f["stale_periods_total"] = len(stale_stamps)
    f["stale_commands_nonzero"] = sum(1 for s in stale_stamps if s in tau_at and np.any(tau_at[s]))
    f["stale_commands_missing"] = sum(1 for s in stale_stamps if s not in tau_at)
    pre = (t >= run.t_fault - 1.5) & (t < run.t_fault) & (code == STATUS_OK)
    if not pre.any():
        raise AssertionError(f"{bag} holds no OK controller status in the 1.5 s before the fault "
                             f"({len(statuses)} statuses; the recorder lost {f['measure_lost']}): nothing to compare with")
    f["pre_median_e1"] = float(np.median(e1[pre]))
    f["pre_peak_tau"] = float(np.max(tau[pre]))
    during = (t >= run.t_fault) & (t < run.t_clear)
    ok_during = during & (code == STATUS_OK)
    f["stale_share_during"] = float(np.mean(code[during] == STATUS_STALE_STATE)) if during.any() else math.nan
    f["peak_tau_during"] = float(np.max(tau[ok_during])) if ok_during.any() else 0.0
    f["peak_e1_during"] = float(np.max(e1[ok_during])) if ok_during.any() else math.nan
    if ok_during.any():
        f["state_age_p50_during"], f["state_age_p99_during"] = map(float, np.percentile(age[ok_during], [50, 99]))
    resumed = np.flatnonzero((code == STATUS_OK) & (t >= run.t_clear))
    f["resumed"] = bool(resumed.size)
    # the stale stretch of the outage: the consecutive stale periods that end where control resumes
    end = resumed[0] if resumed.size else len(t)
    i = end
    while i > 0 and code[i - 1] == STATUS_STALE_STATE and t[i - 1] >= run.t_fault - 0.5:
        i -= 1
    f["stale_periods"] = int(end - i)
    f["stale_flaps_before_fault"] = int(np.sum((code[1:] == STATUS_STALE_STATE) & (code[:-1] == STATUS_OK)
                                               & (t[1:] < run.t_fault)))
    if end > i:
        f["time_to_stale"] = float(t[i] - run.t_fault)
        f["stale_age_at_first"] = float(age[i])
        f["age_before_stale"] = float(age[i - 1]) if i > 0 and code[i - 1] == STATUS_OK else math.nan
        f["theta_hat_held"] = bool(np.all(theta[i:end] == theta[i - 1])) if i > 0 else False
        # integration on the last state during the first state_timeout of the outage
        fresh = np.flatnonzero((code == STATUS_OK) & (t < run.t_fault) & (age < 0.005))
        f["theta_hat_drift_before_stale"] = float(theta[i - 1] - theta[fresh[-1]]) if fresh.size else math.nan
        cmd_t = np.array([stamp_ns(m.header.stamp) for m in commands]) * 1e-9
        t_end = t[end] if end < len(t) else math.inf
        during = [m for m, tc in zip(commands, cmd_t) if t[i] <= tc < t_end]
        f["zero_tau_while_stale"] = bool(all(not np.any(np.asarray(m.tau)) for m in during))
    if resumed.size and end > i > 0 and code[i - 1] == STATUS_OK:
        f["integrals_one_step_error"] = one_step_error(statuses[i - 1], statuses[end], 1.0 / run.rate_hz)
    if resumed.size:
        j = resumed[0]
        f["time_to_resume"] = float(t[j] - run.t_clear)
        f["theta_hat_jump_at_resume"] = float(theta[j] - theta[j - 1]) if j > 0 else math.nan
        f["first_sequence_after"] = int(seq[j])
        before_fault = np.flatnonzero(t < run.t_fault)
        f["last_sequence_before"] = int(seq[before_fault[-1]]) if before_fault.size else -1
        f["theta_hat_after"] = float(theta[j])
        ok = resumed
        f["peak_tau_after"] = float(np.nanmax(tau[ok]))
        f["peak_e1_after"] = float(np.nanmax(e1[ok]))
        below = e1[ok] < f["pre_median_e1"]
        f["time_to_recover"] = math.nan
        for n in range(len(ok)):     # recovered: below the pre-fault median for the next 1 s
            if below[n]:
                window = (t[ok] >= t[ok][n]) & (t[ok] < t[ok][n] + 1.0)
                if t[ok][-1] >= t[ok][n] + 1.0 and below[window].all():
                    f["time_to_recover"] = float(t[ok][n] - run.t_clear)
                    break
    states = [stamp_ns(m.header.stamp) for _, m in data[f"{NS}/state"]]
    f["states_received_ctrl"] = len(states)
    f["_state_stamps"] = states
    f["_command_sequences"] = [m.sequence for m in commands]
    if run.t_activate:   # commands stamped between the restart and the activation: must be none
        f["commands_before_activation"] = sum(1 for m in commands
                                              if run.t_clear <= stamp_ns(m.header.stamp) * 1e-9 < run.t_activate)
    return f


def leftovers(run: Run) -> dict:
    """What a finished scenario left behind: namespaces of its prefix, processes still alive."""
    return {"leftover_namespaces": namespaces(run.hosts.prefix),
            "leftover_processes": [p.pid for p in run.hosts.processes if os.path.exists(f"/proc/{p.pid}")]}


def one_step_error(before, after, Ts: float) -> float:
    """How far the integrals of the first period after an outage are from ONE step of eq. (19) and
    Remark 4 from those of the last period before it (0: nothing was integrated while stale)."""
    from affine_nh_core.config import build_gains, load_config
    from affine_nh_core.controller import integrals_step
    gains = build_gains(load_config())
    e2_p, e2_n = list(before.e2), list(after.e2)
    l1_p = sum(abs(v) for v in e2_p)
    f_p = [(gains.ks + 1.0) * gains.alpha2 * v + before.theta_hat * np.sign(v) for v in e2_p]
    theta, mu, *_ = integrals_step(gains, Ts, e2_n, (before.theta_hat, list(before.mu), f_p, e2_p, l1_p))
    return float(max(abs(theta - after.theta_hat), np.max(np.abs(np.array(mu) - np.array(after.mu)))))


def plant_figures(run: Run, plant_bag: Path, plant_logs: list[str]) -> dict:
    text = "\n".join(plant_logs)
    neutral = [x for x in log_times(text, r"applying zero tau") if x >= run.t_fault - 0.05]
    f = {"neutral_events": len(neutral)}
    data = read_bag(plant_bag, [f"{NS}/control_input", f"{NS}/state"])
    received = np.array([log for log, _ in data[f"{NS}/control_input"]]) * 1e-9
    if neutral:
        f["time_to_neutral"] = neutral[0] - run.t_fault
        before = received[received < neutral[0]]
        f["neutral_after_last_command"] = float(neutral[0] - before[-1]) if before.size else math.nan
    f["commands_received_plant"] = len(received)
    f["_command_sequences_plant"] = [m.sequence for _, m in data[f"{NS}/control_input"]]
    f["_state_stamps_plant"] = [stamp_ns(m.header.stamp) for _, m in data[f"{NS}/state"]]
    return f


def lost_vs_sent(sent: list, received: list, lo=None, hi=None) -> tuple[int, int]:
    """(lost, sent) of the keys sent within [lo, hi] (keys: sequence numbers or stamps)."""
    sent_set = {k for k in sent if (lo is None or k >= lo) and (hi is None or k <= hi)}
    return len(sent_set - set(received)), len(sent_set)


def loop_scenario(workdir: Path, domain_id: int, fault: str, outage: float, windows: Windows = SHORT,
                  rate: str = "1mbit", rate_hz: float = LOOP_RATE_HZ, state_timeout: float = STATE_TIMEOUT,
                  fifo: bool = True) -> dict:
    """partition / controller_kill / plant_kill / rate_limit between controller and plant.

    fifo=False for a 1 kHz loop: on 2 cores its three nodes under SCHED_FIFO leave the measuring
    recorders about 5% of a CPU (measured: 19503 messages lost in one run)."""
    workdir.mkdir(parents=True, exist_ok=True)
    with Run(workdir, domain_id, rate_hz=rate_hz, state_timeout=state_timeout, fifo=fifo) as run:
        run.start_loop({"ctrl_rec": "ctrl", "plant_rec": "plant"})
        time.sleep(windows.pre)
        if fault == "partition":
            run.hosts.link("plant", "down")
        elif fault == "controller_kill":
            run.kill("controller")
        elif fault == "plant_kill":
            run.kill("plant")
        elif fault == "rate_limit":
            run.hosts.rate("plant", rate)
        else:
            raise ValueError(f"unknown fault {fault!r}")
        run.t_fault = time.time()      # the fault is in place (hosts.sh has returned, the node is gone)
        time.sleep(max(0.0, run.t_fault + outage - time.time()))
        run.t_clear = time.time()      # the fault starts to be removed
        if fault == "partition":
            run.hosts.link("plant", "up")
        elif fault == "controller_kill":   # a restarted controller commands only once activated
            run.start_controller(activate=False).wait_for_output(r"unconfigured: waiting for configure", 60)
            time.sleep(UNACTIVATED_WAIT)
            run.t_activate = time.time()
            run.activate_controller()
        elif fault == "plant_kill":
            run.start_plant()
        elif fault == "rate_limit":
            run.hosts.rate("plant", "off")
        if fault == "plant_kill":   # the new plant's time starts once it has found the controller
            run.procs["plant"].wait_for_output(r"controller found: running", 60)
        time.sleep(windows.post)
        run.stop_all()
        plant_logs = [p.read_text(errors="replace") for p in sorted(workdir.glob("plant*.log"))
                      if not p.name.startswith("plant_rec")]
        ctrl = control_figures(run, workdir / "bag_ctrl_rec")
        plant = plant_figures(run, workdir / "bag_plant_rec", plant_logs)
    figures = {"fault": fault, "outage": outage, "rate_hz": rate_hz, "state_timeout": state_timeout, "fifo": fifo,
               "t_fault": run.t_fault, "t_clear": run.t_clear,
               **ctrl, **plant, **leftovers(run)}
    plant_states = figures.pop("_state_stamps_plant")
    ctrl_states = figures.pop("_state_stamps")
    first = plant_states[0] if plant_states else None
    figures["states_lost"], figures["states_sent"] = lost_vs_sent(plant_states, ctrl_states, lo=first)
    sent, received = figures.pop("_command_sequences"), figures.pop("_command_sequences_plant")
    if fault == "controller_kill":   # two controllers, two sequence counters: count messages instead
        figures["commands_lost"], figures["commands_sent"] = max(0, len(sent) - len(received)), len(sent)
    else:
        figures["commands_lost"], figures["commands_sent"] = lost_vs_sent(sent, received, lo=min(received, default=0))
    figures["plant_log_warnings"] = sum(len(re.findall(r"^\[WARN\]", t, re.MULTILINE)) for t in plant_logs)
    (workdir / "figures.json").write_text(json.dumps(figures, indent=2, default=float))
    return figures


def recorder_scenario(workdir: Path, domain_id: int, fault: str, outage: float, windows: Windows = SHORT) -> dict:
    """recorder_partition / recorder_restart: a recorder on a third host against one on `ctrl`."""
    from affine_nh_msgs.msg import RecorderStatus  # noqa: F401  (the bag decoder needs the type)
    workdir.mkdir(parents=True, exist_ok=True)
    rec_bag = workdir / "bag_rec"
    with Run(workdir, domain_id, host_names=("plant", "ctrl", "rec")) as run:
        run.start_loop({"ctrl_rec": "ctrl", "rec": "rec"})
        time.sleep(windows.pre)
        if fault == "recorder_partition":
            run.hosts.link("rec", "down")
        elif fault == "recorder_restart":
            t_signal = time.time()
            rc = run.stop("rec", signal.SIGTERM)
            assert rc == 0, run.procs["rec"].describe()
            first_bag_bytes = b"".join(p.read_bytes() for p in sorted(rec_bag.glob("*")))
        else:
            raise ValueError(f"unknown fault {fault!r}")
        run.t_fault = t_signal if fault == "recorder_restart" else time.time()
        time.sleep(max(0.0, run.t_fault + outage - time.time()))
        run.t_clear = time.time()
        if fault == "recorder_partition":
            run.hosts.link("rec", "up")
        else:   # the same command line again: a second bag next to the first
            run.start_recorder("rec", "rec", rec_bag, "-p", "suite:=true", "-p", "if_exists:=new")
        time.sleep(windows.post)
        run.stop_all()
    topics = [f"{NS}/control_input", f"{NS}/state", f"{NS}/controller_status"]
    reference = read_bag(workdir / "bag_ctrl_rec", topics)
    bags = [rec_bag] + ([workdir / "bag_rec_2"] if fault == "recorder_restart" else [])
    recorded = [read_bag(b, topics + [f"{NS}/recorder_status"]) for b in bags]
    f = {"fault": fault, "outage": outage, "t_fault": run.t_fault, "t_clear": run.t_clear, "bags": [str(b) for b in bags],
         **leftovers(run)}
    if fault == "recorder_restart":
        now = b"".join(p.read_bytes() for p in sorted(rec_bag.glob("*")))
        f["first_bag_unchanged"] = now == first_bag_bytes
        first_end = max(stamp_ns(m.header.stamp) for _, m in recorded[0][f"{NS}/state"])
        second_start = min(stamp_ns(m.header.stamp) for _, m in recorded[1][f"{NS}/state"])
        f["restart_gap_s"] = (second_start - first_end) * 1e-9
    key = {f"{NS}/control_input": lambda m: m.sequence, f"{NS}/state": lambda m: stamp_ns(m.header.stamp),
           f"{NS}/controller_status": lambda m: stamp_ns(m.header.stamp)}
    fault_ns, clear_ns = int(run.t_fault * 1e9), int(run.t_clear * 1e9)
    from affine_nh_bag.gaps import GapFinder
    finder = GapFinder()
    for bag in recorded:
        for topic in topics:
            for _, m in bag[topic]:
                finder.add(topic, stamp_ns(m.header.stamp))
    gap_list = finder.as_list()
    for topic in topics:
        name = topic.rsplit("/", 1)[1]
        ref = [(stamp_ns(m.header.stamp), key[topic](m)) for _, m in reference[topic]]
        got = set(key[topic](m) for bag in recorded for _, m in bag[topic])
        mine = sorted(stamp_ns(m.header.stamp) for bag in recorded for _, m in bag[topic])
        first_rec = mine[0] if mine else 0
        before = [k for s, k in ref if first_rec <= s < fault_ns - (0.05e9 if fault == "recorder_restart" else 0.2e9)]
        # complete after: from its first message after the fault (a restarted recorder needs discovery)
        resumed_at = min((s for s in mine if s > clear_ns), default=None)
        after = [k for s, k in ref if resumed_at is not None and resumed_at <= s <= mine[-1]]
        f[f"{name}_lost_before"] = sum(k not in got for k in before)
        f[f"{name}_before"] = len(before)
        f[f"{name}_lost_after"] = sum(k not in got for k in after)
        f[f"{name}_after"] = len(after)
        within = [(s, k) for s, k in ref if mine and first_rec <= s <= mine[-1]]
        f[f"{name}_lost"], f[f"{name}_sent"] = sum(k not in got for _, k in within), len(within)
        spans = [(g["start_ns"], g["end_ns"]) for g in gap_list if g["topic"] == topic]
        f[f"{name}_lost_in_gaps"] = sum(1 for s, k in within if k not in got and any(a < s < b for a, b in spans))
    # the gap as the recorder reports it: its last RecorderStatus (recorded in its own bag) and bag.sh info
    # its own statuses only: the measuring recorders publish RecorderStatus on the same topic
    own = [m for _, m in recorded[-1][f"{NS}/recorder_status"] if Path(m.bag_path).name == bags[-1].name]
    last_status = own[-1] if own else None
    f["status_gaps"] = [] if last_status is None else [
        {"topic": t, "start": stamp_ns(a) * 1e-9, "end": stamp_ns(b) * 1e-9}
        for t, a, b in zip(last_status.gap_topics, last_status.gap_starts, last_status.gap_ends)]
    f["status_received"] = {} if last_status is None else dict(zip(last_status.topics, map(int, last_status.received)))
    (workdir / "figures.json").write_text(json.dumps(f, indent=2, default=float))
    return f

