"""The robustness study (scripts/study.sh robustness): actuation delay x boundary layer over a scenario
(default: the paper's, at 50 Hz for 120 s), with the vectorised batch.

For every (delay, phi) it reports the median |e1| over the last 20 s and the drift of Theta_hat over
the second half (Theta_hat(T) - Theta_hat(T/2), and relative to Theta_hat(T/2)); the curves with
phi sweep the boundary layer alone (every other option as configured, off for the paper), and one
more curve runs the vessel defaults (config/vessel.yaml) over the same delays.
"""
from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

from .batch import run_batch
from .outputs import write_text, writing

DELAYS_S = (0.0, 0.01, 0.02, 0.03, 0.04, 0.05)
BOUNDARY_LAYERS = (0.0, 0.1, 0.3, 1.0)
WINDOW_S = 20.0    # the settled window the study judges a run by (e1_norm_median_last_20s)
FIELDS = ("curve", "delay_s", "boundary_layer", "e1_norm_initial", "e1_norm_median_last_20s", "e1_reduction",
          "theta_hat_half", "theta_hat_final", "theta_hat_drift", "theta_hat_drift_percent", "saturated_fraction",
          "error")


def _progress_printer():
    """A progress line on stderr at most every 10 s, for a long batch (a 1e5 s study said nothing for minutes)."""
    last = [time.perf_counter()]

    def progress(k: int, total: int) -> None:
        now = time.perf_counter()
        if now - last[0] >= 10.0:
            last[0] = now
            print(f"[study] {k} of {total} periods of this sweep ({100.0 * k / total:.1f} %)", file=sys.stderr, flush=True)
    return progress


def sweep(config, delays=DELAYS_S, boundary_layers=BOUNDARY_LAYERS, label: str | None = None,
          progress=None) -> list:
    """Rows of FIELDS, one per (phi, delay), from one batch over all pairs."""
    pairs = [(phi, d) for phi in boundary_layers for d in delays]
    traces: dict = {}
    summaries = run_batch(config, {"actuation_delay": np.array([d for _, d in pairs]),
                                   "boundary_layer": np.array([phi for phi, _ in pairs])},
                          progress=progress, traces=traces)
    t = traces["t"]
    last = t >= t[-1] - WINDOW_S
    half = int(np.argmin(np.abs(t - t[-1] / 2.0)))
    rows = []
    for j, ((phi, delay), s) in enumerate(zip(pairs, summaries)):
        ok = s["error"] is None
        e1 = traces["e1_norm"][:, j]
        theta = traces["theta_hat"][:, j]
        median = float(np.median(e1[last])) if ok else float("nan")
        drift = float(theta[-1] - theta[half]) if ok else float("nan")
        rows.append({
            "curve": label or (f"phi = {phi:g}" if phi > 0 else "sgn (paper)"),
            "delay_s": float(delay), "boundary_layer": float(phi), "e1_norm_initial": float(e1[0]),
            "e1_norm_median_last_20s": median, "e1_reduction": float(e1[0] / median) if ok else float("nan"),
            "theta_hat_half": float(theta[half]), "theta_hat_final": float(theta[-1]) if ok else float("nan"),
            "theta_hat_drift": drift, "theta_hat_drift_percent": 100.0 * drift / float(theta[half]) if ok else float("nan"),
            "saturated_fraction": float(np.mean(traces["tau_saturated"][:, j])), "error": s["error"]})
    return rows


def robustness(config, vessel_config=None, out_dir=".", delays=DELAYS_S, boundary_layers=BOUNDARY_LAYERS,
               progress=None) -> dict:
    """Run the study, write robustness.png, robustness.csv and robustness.json into out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = sweep(config, delays, boundary_layers, progress=progress)
    if vessel_config is not None:
        phi = vessel_config.controller.boundary_layer[0]
        rows += sweep(vessel_config, delays, (phi,), label="vessel defaults (config/vessel.yaml)", progress=progress)
    with writing(out / "robustness.csv") as path, open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    result = {"scenario": config.scenario, "control_rate_hz": config.run.control_rate_hz,
              "duration_s": config.run.duration, "delays_s": list(delays), "boundary_layers": list(boundary_layers),
              "vessel": None if vessel_config is None else vessel_config.to_flat_dict(), "rows": rows}
    strict = dict(result, rows=[{key: (None if isinstance(v, float) and v != v else v) for key, v in r.items()}
                                for r in rows])              # NaN (a stopped run) as null: strict JSON
    write_text(out / "robustness.json", json.dumps(strict, indent=1, allow_nan=False) + "\n")
    plot_robustness(rows, out / "robustness.png", config)
    return result


def plot_robustness(rows: list, path, config) -> Path:
    """Two panels against delay (ms), one curve per boundary layer: median |e1| and Theta_hat drift."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    stopped = []
    for curve in dict.fromkeys(r["curve"] for r in rows):
        sel = [r for r in rows if r["curve"] == curve]
        d = [1000.0 * r["delay_s"] for r in sel]
        style = dict(marker="o", linestyle="--" if curve.startswith("vessel") else "-")
        ax1.semilogy(d, [r["e1_norm_median_last_20s"] for r in sel], label=curve, **style)
        ax2.plot(d, [r["theta_hat_drift_percent"] for r in sel], label=curve, **style)
        stopped += [1000.0 * r["delay_s"] for r in sel if r["error"] is not None]
    if stopped:   # runs that stopped (diverged to a singular S^T B): crosses on the top edge
        top = ax1.get_ylim()[1]
        ax1.plot(stopped, [top] * len(stopped), "x", color="k", label="run stopped (diverged)")
    T = config.run.duration
    ax1.set(xlabel="actuation delay (ms)", ylabel=r"median $\|e_1\|$ over the last 20 s (m, rad)",
            title=f"tracking error at {config.run.control_rate_hz:g} Hz, {T:g} s")
    ax2.set(xlabel="actuation delay (ms)", ylabel=rf"$\hat\Theta$ drift, {T / 2:g} s to {T:g} s (%)",
            title=r"parameter drift of $\hat\Theta$")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    from .plots import save_figure
    return save_figure(fig, path, dpi=110)


def main(argv=None) -> int:
    """scripts/study.sh robustness [--config FILE] [--vessel FILE] [--duration S] [--rate HZ] [--set K=V] [--out DIR]"""
    import argparse
    import os
    import sys
    import time

    from .config import load_config, parse_overrides
    from .errors import AffineNHError, ConfigError
    from .inputs import check_input_file
    from .system_file import checkout_root

    parser = argparse.ArgumentParser(prog="study.sh", description="Studies over the batch. robustness: actuation "
                                     "delay 0-50 ms x boundary layer over a scenario (default: the paper's at "
                                     "50 Hz for 120 s); writes robustness.png, .csv and .json.")
    parser.add_argument("study", choices=("robustness",))
    parser.add_argument("--config", metavar="FILE", help="run configuration (default config/paper.yaml)")
    parser.add_argument("--vessel", metavar="FILE", help="the robust defaults to compare (default config/vessel.yaml;"
                        " 'none' to skip)")
    parser.add_argument("--duration", type=float, default=120.0, metavar="S", help="run.duration (default 120)")
    parser.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="run.control_rate_hz (default 50)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a key (both configurations)")
    parser.add_argument("--out", metavar="DIR", help="output directory (default runs/study-robustness-<UTC time>)")
    args = parser.parse_args(argv)
    root = checkout_root()
    try:
        overrides = parse_overrides(args.set)
        overrides.update({"run.duration": args.duration, "run.control_rate_hz": args.rate})
        default = str(root / "config" / "paper.yaml") if root else None
        if args.config:
            check_input_file(args.config, "--config")
        config = load_config(args.config or default, overrides)
        vessel_path = args.vessel or (str(root / "config" / "vessel.yaml") if root else "none")
        if vessel_path != "none":
            check_input_file(vessel_path, "--vessel")
        vessel = None if vessel_path == "none" else load_config(vessel_path, overrides)
    except ConfigError as exc:
        print(f"study.sh: {exc}", file=sys.stderr)
        return 2
    if not args.duration > WINDOW_S:   # the figures are over the last WINDOW_S: a shorter run gives numbers of nothing
        print(f"study.sh: --duration must be more than {WINDOW_S:g} s (the study's median |e1| is over the last "
              f"{WINDOW_S:g} s and its drift from half the run to its end), got {args.duration:g}; the paper's is 120",
              file=sys.stderr)
        return 2
    out = Path(args.out or (root or Path(".")) / "runs" / f"study-robustness-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}")
    from .resources import check_run_size
    try:  # sizes and --out checked before the sweep: both are bad input (exit 2)
        for cfg, runs in ((config, len(DELAYS_S) * len(BOUNDARY_LAYERS)), (vessel, len(DELAYS_S))):
            if cfg is not None:
                check_run_size(cfg, "batch", runs=runs)
    except ConfigError as exc:
        print(f"study.sh: {exc}", file=sys.stderr)
        return 2
    from .outputs import OutDirBusy, held_run_files, lock_out_dir
    try:  # one run per directory (the lock of run_sim.sh, simulate.sh and analyze.sh), held to the end
        lock = lock_out_dir(out, "study.sh")   # noqa: F841 - referenced: released when the process ends
    except OutDirBusy as exc:
        print(f"study.sh: error: {exc}", file=sys.stderr)
        return 2
    held = held_run_files(out)
    if held:
        print(f"study.sh: error: --out {out} holds a run already ({', '.join(held)}): choose another --out or "
              "remove it", file=sys.stderr)
        return 2
    try:
        out.mkdir(parents=True, exist_ok=True)
        if not os.access(out, os.W_OK):
            raise PermissionError(13, "not writable")
    except OSError as exc:
        print(f"study.sh: error: --out {out}: cannot create a writable directory: {exc.strerror or exc}", file=sys.stderr)
        return 2
    wall = time.perf_counter()
    try:
        result = robustness(config, vessel, out, progress=_progress_printer())
    except ConfigError as exc:  # a bad value found during the sweep is bad input too
        print(f"study.sh: {exc}", file=sys.stderr)
        return 2
    except AffineNHError as exc:
        print(f"study.sh: {exc}", file=sys.stderr)
        return 1
    for r in result["rows"]:
        print(f"{r['curve']:>40s}  delay {1000 * r['delay_s']:4.0f} ms  median |e1| {r['e1_norm_median_last_20s']:.3g}"
              f"  reduction {r['e1_reduction']:7.1f}x  Theta_hat drift {r['theta_hat_drift_percent']:+8.2f} %"
              + (f"  ({r['error']})" if r["error"] else ""))
    print(f"study.sh: {len(result['rows'])} runs in {time.perf_counter() - wall:.1f} s; wrote {out}/robustness.png, "
          f"robustness.csv, robustness.json")
    return 0


if __name__ == "__main__":
    from .commands import interrupted, raise_on_sigterm
    raise_on_sigterm()   # SIGTERM ends like Ctrl-C: one line, 143
    try:
        raise SystemExit(main())
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: a message, not a traceback
        raise SystemExit(interrupted("study.sh", exc, "files already written to the output directory may be "
                                     "incomplete"))
