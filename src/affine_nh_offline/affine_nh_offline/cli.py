"""Command line of the offline closed loop (scripts/simulate.sh):

    python -m affine_nh_offline.cli [--config FILE] [--scenario NAME] [--duration S] [--rate HZ]
                                    [--out DIR] [--set KEY=VALUE ...] [--quiet]

Writes timeseries.npz, fig2_e1.png, fig3_e1_dot.png, fig4_theta_hat_e_lambda.png, fig5_tau.png,
trajectory.png, summary.json and config.yaml (the resolved configuration) into DIR: one that holds no run
yet and that no other run (simulate.sh, run_sim.sh, analyze.sh) is writing (docs/interfaces.md, "output lock").
Exit codes: 0 success, 1 the run stopped (e.g. singular S^T B; partial data is saved), 2 bad input,
141 stdout (the output directory line) closed by its reader: silent, the files written, as `yes | head`.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import json
import sys
import time
from pathlib import Path
from typing import Sequence

from affine_nh_core.config import parse_overrides
from affine_nh_core.errors import AffineNHError, ConfigError
from affine_nh_core.inputs import check_input_file
from affine_nh_core.outputs import OutDirBusy, WriteError, held_run_files, lock_out_dir, write_text
from affine_nh_core.system_file import checkout_root

EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def build_parser() -> argparse.ArgumentParser:
    from affine_nh_core.config import SCENARIOS
    p = argparse.ArgumentParser(
        prog="simulate.sh",
        description="Run the adaptive controller against the exact constrained plant offline and write the "
                    "timeseries, the paper's Figs. 2-5 and summary.json.")
    p.add_argument("--config", metavar="FILE", help="YAML run configuration (default: config/paper.yaml for the "
                   "paper scenario; otherwise the scenario's built-in values)")
    p.add_argument("--scenario", metavar="NAME", choices=sorted(SCENARIOS),
                   help=f"named scenario, one of {', '.join(SCENARIOS)} (default: paper)")
    p.add_argument("--duration", metavar="S", type=float, help="run.duration in seconds")
    p.add_argument("--rate", metavar="HZ", type=float, help="run.control_rate_hz (integrator_dt is adjusted to "
                   "divide the period unless set explicitly)")
    p.add_argument("--out", metavar="DIR", help="output directory, holding no run yet (default: runs/sim-<UTC timestamp>/)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="override one key, e.g. --set controller.ks=2 --set run.integrator_dt=5e-4 (repeatable; "
                        "a key this configuration does not read, e.g. reference.offset with "
                        "reference.type=paper_sinusoid, is an error)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--bag", nargs="?", const="bag", metavar="DIR",
                   help="also write the run as an MCAP bag (rosbag2 layout) via affine_nh_bag; DIR relative to "
                        "--out, default <out>/bag")
    return p


def resolve_config(args):
    """RunConfig from the parsed arguments (ConfigError on bad input)."""
    from affine_nh_core.config import load_config, unused_keys
    from affine_nh_core.plant import substeps
    from affine_nh_core.resources import check_run_size
    from affine_nh_core.schema import config_entries
    overrides = parse_overrides(args.set)
    for option, key in (("--duration", "run.duration"), ("--rate", "run.control_rate_hz")):
        if getattr(args, option[2:]) is not None and key in overrides:
            raise ConfigError(key, f"given by both {option} and --set; give it once")
    set_keys = list(overrides)
    if args.duration is not None:
        overrides["run.duration"] = args.duration
    config_path = args.config
    scenario = args.scenario
    if config_path is None and scenario in (None, "paper"):
        root = checkout_root()
        if root is not None:
            config_path = root / "config" / "paper.yaml"
        scenario = "paper"
    if config_path is not None:
        check_input_file(config_path, "--config")
    if args.rate is not None:
        config_entries()["run.control_rate_hz"].check_value(args.rate, finite=True)   # the schema's words
        overrides["run.control_rate_hz"] = args.rate
        if "run.integrator_dt" not in overrides:
            base = load_config(config_path, {k: v for k, v in overrides.items()
                                             if k not in ("run.control_rate_hz",)}, scenario)
            period = 1.0 / args.rate
            overrides["run.integrator_dt"] = period / substeps(period, base.run.integrator_dt)
    cfg = load_config(config_path, overrides, scenario)
    check_run_size(cfg, "offline")
    unused = unused_keys(cfg)
    for key in set_keys:
        if key in unused:
            raise ConfigError(key, f"has no effect with {unused[key]}")
    if scenario is None and args.config is None:
        cfg.scenario = "paper"
    return cfg, config_path


def claim_out_dir(out_dir: Path, bag: str | None):
    """Lock out_dir for this run and check it holds no run (nor the --bag DIR) yet; the lock, or a message (exit 2)."""
    try:
        lock = lock_out_dir(out_dir, "simulate.sh")
    except OutDirBusy as exc:
        return str(exc)
    found = held_run_files(out_dir)
    refusal = (f"--out {out_dir} holds a run already ({', '.join(found)}): choose another --out or remove it"
               if found else None)
    if bag and (out_dir / bag).exists():  # checked before the run, not after it (a bag never overwrites)
        refusal = (f"--bag: {out_dir / bag}: already exists; a recording never overwrites a bag "
                   f"(choose another --out or --bag DIR)")
    if out_dir.exists() and not out_dir.is_dir():
        refusal = f"--out {out_dir}: exists and is not a directory"
    if refusal and lock is not None:
        lock.close()
    return refusal or lock


def default_out_dir() -> Path:
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    root = checkout_root() or Path.cwd()
    return root / "runs" / f"sim-{stamp}"


class _Progress:
    """Prints progress (every 10 %, or a live line on a terminal) for runs longer than ~2 s."""

    def __init__(self, stream=sys.stderr, enabled=True):
        self.stream, self.enabled = stream, enabled
        self.t0 = time.perf_counter()
        self.last_decile = 0
        self.tty = hasattr(stream, "isatty") and stream.isatty()

    def __call__(self, k: int, K: int) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.t0
        decile = int(10 * k / K)
        eta = elapsed * (K - k) / max(k, 1)
        if self.tty:
            self.stream.write(f"\r[simulate] {100 * k / K:5.1f} %  step {k}/{K}  elapsed {elapsed:5.1f} s  "
                              f"eta {eta:5.1f} s")
            if k == K:
                self.stream.write("\n")
            self.stream.flush()
        elif decile > self.last_decile:
            self.last_decile = decile
            self.stream.write(f"[simulate] {100 * k / K:5.1f} %  step {k}/{K}  elapsed {elapsed:.1f} s\n")
            self.stream.flush()


def write_outputs(ts, cfg, out_dir: Path, wall_time_s: float) -> dict:
    """Write timeseries.npz, the figures, summary.json and config.yaml; return ({name: path}, summary).

    A bag writer (affine_nh_bag, `--bag FILE`) hooks in after this call in main()."""
    from affine_nh_core.closed_loop import summarize
    from affine_nh_core.config import build_model
    from affine_nh_core.plots import plot_paper_figures, plot_trajectory
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"timeseries": ts.save_npz(out_dir / "timeseries.npz")}
    for path in plot_paper_figures(ts, out_dir=out_dir):
        paths[path.stem] = path
    model = build_model(cfg)
    paths["trajectory"] = plot_trajectory(ts, out_dir / "trajectory.png", stream=getattr(model, "stream", None))
    from affine_nh_core.config import build_robust_options
    if build_robust_options(cfg).active:
        from affine_nh_core.plots import ROBUST_STATUS_FILE, plot_robust_status
        paths["robust_status"] = plot_robust_status(ts, out_dir / ROBUST_STATUS_FILE)
    summary = summarize(ts, cfg.scenario, wall_time_s, cfg.run.control_rate_hz, cfg.run.duration)
    write_text(out_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
    paths["summary"] = out_dir / "summary.json"
    cfg.save(out_dir / "config.yaml")
    paths["config"] = out_dir / "config.yaml"
    return paths, summary


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        cfg, config_path = resolve_config(args)
    except ConfigError as exc:
        print(f"simulate: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    out_dir = Path(args.out) if args.out else default_out_dir()
    lock = claim_out_dir(out_dir, args.bag)  # held for the whole run: one run per directory, before it is touched
    if isinstance(lock, str):
        print(f"simulate: error: {lock}", file=sys.stderr)
        return EXIT_BAD_INPUT
    with lock if lock is not None else contextlib.nullcontext():
        return run_into(args, cfg, config_path, out_dir)


def run_into(args, cfg, config_path, out_dir: Path) -> int:
    """Run the closed loop and write its outputs into out_dir (claimed by main); the exit code."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"simulate: error: --out {out_dir}: cannot create: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    from affine_nh_core.closed_loop import run_closed_loop
    log = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr))
    log(f"[simulate] scenario {cfg.scenario}" + (f" from {config_path}" if config_path else "")
        + f": {cfg.run.duration:g} s at {cfg.run.control_rate_hz:g} Hz ({cfg.samples} samples), "
          f"plant {cfg.plant.system} ("
        + ("" if cfg.plant.system.startswith("file:") else f"{cfg.plant.input_matrix} B, ")
        + f"{cfg.plant.integrator} dt={cfg.run.integrator_dt:g} s)")
    t0 = time.perf_counter()
    try:
        ts = run_closed_loop(cfg, progress=_Progress(enabled=not args.quiet))
    except AffineNHError as exc:
        partial = getattr(exc, "partial", None)
        print(f"simulate: run failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        if partial is not None and len(partial) > 0:
            try:
                path = partial.save_npz(out_dir / "timeseries_partial.npz")
                cfg.save(out_dir / "config.yaml")
            except WriteError as write_exc:
                print(f"simulate: error: {write_exc}", file=sys.stderr)
                return EXIT_RUN_FAILED
            print(f"simulate: the {len(partial)} rows before the failure are in {path}", file=sys.stderr)
        return EXIT_RUN_FAILED
    wall = time.perf_counter() - t0
    try:
        paths, summary = write_outputs(ts, cfg, out_dir, wall)
    except WriteError as exc:  # disk full: the partial file is removed, the ones before it are complete
        print(f"simulate: error: {exc}", file=sys.stderr)
        return EXIT_RUN_FAILED
    if args.bag:
        try:  # affine_nh_bag (mcap + mcap-ros2-support only; no ROS import)
            from affine_nh_bag.offline import write_timeseries_bag
            from affine_nh_bag.bagfile import BagError
            from affine_nh_core.config import build_reference
        except ImportError as exc:
            print(f"simulate: error: --bag needs affine_nh_bag (src/affine_nh_bag on PYTHONPATH): {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        try:
            paths["bag"] = write_timeseries_bag(ts, out_dir / args.bag, run_info={
                "scenario": cfg.scenario, "control_rate_hz": cfg.run.control_rate_hz,
                "duration_s": cfg.run.duration, "config": cfg.to_yaml()}, reference=build_reference(cfg))
        except BagError as exc:
            print(f"simulate: error: --bag: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except OSError as exc:  # disk full while writing: the writer removed the incomplete bag
            print(f"simulate: error: cannot write {out_dir / args.bag}: {exc.strerror or exc} (the incomplete bag "
                  f"was removed)", file=sys.stderr)
            return EXIT_RUN_FAILED
    log(f"[simulate] done in {wall:.2f} s: |e1| {summary['e1_norm_initial']:.4g} -> {summary['e1_norm_final']:.4g} "
        + (f"(at 10 s {summary['e1_norm_at_10s']:.4g})" if summary['e1_norm_at_10s'] is not None else "")
        + f", theta_hat_max {summary['theta_hat_max']:.4g}, "
        f"max|tau| {[round(v, 4) for v in summary['tau_max_abs']]}, "
        f"max|constraint residual| {summary['constraint_residual_max_abs']:.3g}")
    log(f"[simulate] wrote into {out_dir}:")
    for name, path in paths.items():
        log(f"  {Path(path).name}")
    print(out_dir)
    return EXIT_OK


if __name__ == "__main__":
    from affine_nh_core.commands import interrupted, raise_on_sigterm
    from affine_nh_core.errors import closed_stdout_exit
    raise_on_sigterm()   # SIGTERM ends like Ctrl-C: one line, 143 (it died of the signal without a word)
    try:
        code = main()
        sys.stdout.flush()  # a closed stdout raises here, not in the flush at exit
        sys.exit(code)
    except BrokenPipeError:
        sys.exit(closed_stdout_exit())
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: a message, not a traceback
        sys.exit(interrupted("simulate", exc, "files already written to the output directory may be incomplete"))
