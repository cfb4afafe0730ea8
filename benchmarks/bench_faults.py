"""Fault report (not a test): the scenarios of test/network/fault_scenarios.py with full windows,
across namespaced hosts; prints one table row per fault. Run by scripts/bench_faults.sh.

Times are from the instant the fault is in place (link down, node killed, limit set) or starts
to be removed (link up, restart command, limit off). Peak |tau| after the fault is given against
the peak of the 1.5 s before the fault in the same run (the baseline).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO / "test"), str(REPO / "test" / "network")]

from affine_nh_core.commands import interrupted, raise_on_sigterm  # noqa: E402
from fault_scenarios import FULL, SHORT, loop_scenario, recorder_scenario  # noqa: E402
from netns_hosts import netns_unavailable  # noqa: E402

# name, fault, outage s, loop rate Hz, state_timeout s
SCENARIOS = [
    ("partition 1 s", "partition", 1.0, 200.0, 0.05),
    ("partition 5 s", "partition", 5.0, 200.0, 0.05),
    ("controller SIGKILL, restart 2 s", "controller_kill", 2.0, 200.0, 0.05),
    ("plant SIGKILL, restart 2 s", "plant_kill", 2.0, 200.0, 0.05),
    ("1 Mbit/s 5 s, 1 kHz", "rate_limit", 5.0, 1000.0, 0.05),
    ("1 Mbit/s 5 s, 1 kHz, state_timeout 5 ms", "rate_limit", 5.0, 1000.0, 0.005),
    ("recorder partition 3 s", "recorder_partition", 3.0, 200.0, 0.05),
    ("recorder restart", "recorder_restart", 1.0, 200.0, 0.05),
]


def fmt(value, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:.{digits}f}"


def row(name: str, f: dict) -> list[str]:
    if f["fault"].startswith("recorder"):
        lost = sum(f[f"{t}_lost"] for t in ("state", "control_input", "controller_status"))
        sent = sum(f[f"{t}_sent"] for t in ("state", "control_input", "controller_status"))
        gaps = [g["end"] - g["start"] for g in f.get("status_gaps", [])]
        return [name, "-", "-", "-", "-", "-",
                f"{lost}/{sent} not in bag" + (f"; gap reported {max(gaps):.2f} s" if gaps else "")
                + (f"; {f['restart_gap_s']:.2f} s between the bags" if "restart_gap_s" in f else ""),
                "first bag unchanged" if f.get("first_bag_unchanged") else
                ("nothing lost outside the gap" if all(f[f"{t}_lost_before"] == f[f"{t}_lost_after"] == 0
                                                      for t in ("state", "control_input")) else "LOST outside gap")]
    ratio = f["peak_tau_after"] / f["pre_peak_tau"] if f.get("peak_tau_after") and f["pre_peak_tau"] else math.nan
    return [name, fmt(f.get("time_to_neutral")), fmt(f.get("time_to_stale")), fmt(f.get("time_to_resume")),
            fmt(f.get("time_to_recover"), 2),
            f"{fmt(f.get('peak_tau_after'), 2)} ({fmt(ratio, 2)}x)",
            f"states {f['states_lost']}/{f['states_sent']}, commands {f['commands_lost']}/{f['commands_sent']}",
            (f"stale {f['stale_share_during'] * 100:.0f}% of periods during; "
             if not math.isnan(f.get("stale_share_during", math.nan)) else "") +
            f"tau finite {f['all_tau_finite']}, tau=0 when stale {f['stale_commands_nonzero'] == 0}"]


HEADER = ["fault", "to neutral s", "to stale s", "to resume s", "to recover s", "peak |tau| after (x pre)",
          "lost / sent", "safety"]


def table(rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in [HEADER] + rows) for i in range(len(HEADER))]
    lines = ["| " + " | ".join(h.ljust(w) for h, w in zip(HEADER, widths)) + " |",
             "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    lines += ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |" for r in rows]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="bench_faults.sh", description=__doc__.splitlines()[0])
    parser.add_argument("--only", action="append", default=[], help="run only faults whose name contains this")
    parser.add_argument("--short", action="store_true", help="the tests' shorter windows")
    parser.add_argument("--out", help="keep bags, logs and figures.json here (default: a temporary directory)")
    args = parser.parse_args(argv)
    if args.out and Path(args.out).exists() and not Path(args.out).is_dir():
        parser.error(f"--out {args.out}: exists and is not a directory")
    why = netns_unavailable()
    if why:
        print(f"bench_faults.sh: {why}", file=sys.stderr)
        return 2
    domain_id = int(os.environ.get("ROS_DOMAIN_ID", "0"))
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="affine_nh_faults_"))
    windows = SHORT if args.short else FULL
    chosen = [s for s in SCENARIOS if not args.only or any(o in s[0] for o in args.only)]
    if not chosen:
        print(f"bench_faults.sh: --only {args.only} matches none of: {', '.join(s[0] for s in SCENARIOS)}",
              file=sys.stderr)
        return 2
    raise_on_sigterm()
    try:
        return _report(chosen, out, windows, domain_id)
    except KeyboardInterrupt as exc:   # Ctrl-C or SIGTERM: the scenarios' finally blocks stopped their hosts
        return interrupted("bench_faults.sh", exc, f"the table is not printed; outputs in {out}")


def _report(chosen: list, out: Path, windows, domain_id: int) -> int:
    """Each chosen scenario in turn, then the table."""
    print(f"[bench_faults] {len(chosen)} scenario(s), windows pre {windows.pre:g} s / post {windows.post:g} s, "
          f"output {out}", flush=True)
    rows, failed = [], []
    for name, fault, outage, rate_hz, state_timeout in chosen:
        workdir = out / name.replace(" ", "_").replace("/", "").replace(",", "")
        shutil.rmtree(workdir, ignore_errors=True)
        t0 = time.monotonic()
        try:
            if fault.startswith("recorder"):
                f = recorder_scenario(workdir, domain_id, fault, outage, windows)
            else:
                f = loop_scenario(workdir, domain_id, fault, outage, windows, rate_hz=rate_hz,
                                  state_timeout=state_timeout, fifo=rate_hz <= 200.0)
        except Exception as exc:  # noqa: BLE001 - report it, run the others
            print(f"[bench_faults] {name}: FAILED: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
            failed.append(name)
            continue
        rows.append(row(name, f))
        print(f"[bench_faults] {name}: done in {time.monotonic() - t0:.0f} s ({workdir}/figures.json)", flush=True)
        print(json.dumps({k: v for k, v in f.items() if not k.startswith("_")}, default=float), flush=True)
    print()
    print(table(rows))
    if failed:
        print(f"bench_faults.sh: {len(failed)} scenario(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
