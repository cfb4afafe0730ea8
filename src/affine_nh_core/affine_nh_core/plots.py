"""The paper's Figs. 2-5 and a river-plane trajectory plot, for one run or several overlaid.

Every function takes `runs`: a Timeseries, a list of Timeseries (with `labels`), or a list of
(label, Timeseries) pairs.  Uses the Agg backend (no display needed).
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .closed_loop import Timeseries  # noqa: E402

Z_UNITS = {"s": "m", "theta": "rad"}
#: what each component of z is, for legends: e1 has the components of z, e1_dot those of z'
Z_LABELS = {"s": "s (arc length)", "theta": r"$\theta$ (heading)"}
Z_RATE_LABELS = {"s": r"$\dot s$ (arc-length rate)", "theta": r"$\dot\theta$ (yaw rate)"}
INPUT_UNITS = {"tau_surge": "N", "tau_yaw": "N m", "tau_right": "N m", "tau_left": "N m"}
INPUT_LABELS = {"tau_surge": r"$\tau_1$ (surge force)", "tau_yaw": r"$\tau_2$ (yaw moment)",
                "tau_right": r"$\tau_1$ (right wheel torque)", "tau_left": r"$\tau_2$ (left wheel torque)"}
LINESTYLES = ("-", "--", ":", "-.")
COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")
FIGURE_FILES = ("fig2_e1.png", "fig3_e1_dot.png", "fig4_theta_hat_e_lambda.png", "fig5_tau.png")


def save_figure(fig, path, dpi: int = 120) -> Path:
    """fig.savefig(path) and close fig; a failed write (disk full) is WriteError and leaves no partial PNG."""
    from .outputs import writing
    try:
        with writing(path):
            fig.savefig(path, dpi=dpi)
    finally:
        plt.close(fig)
    return Path(path)


def _runs(runs, labels=None) -> list:
    if isinstance(runs, Timeseries):
        runs = [runs]
    runs = list(runs)
    out = []
    for i, item in enumerate(runs):
        if isinstance(item, tuple):
            label, ts = item
        else:
            ts = item
            label = labels[i] if labels is not None and i < len(labels) else (
                ts.meta.get("scenario", f"run {i + 1}") if len(runs) > 1 else None)
        out.append((label, ts))
    return out


def _z_names(ts, k):
    names = ts.meta.get("z_names") or [f"z{i + 1}" for i in range(k)]
    return list(names)[:k] + [f"z{i + 1}" for i in range(len(names), k)]


def _input_names(ts, r):
    names = ts.meta.get("input_names") or [f"tau{i + 1}" for i in range(r)]
    return list(names)[:r] + [f"tau{i + 1}" for i in range(len(names), r)]


def _label(run_label, comp_label):
    return comp_label if run_label is None else f"{comp_label}, {run_label}"


def _error_figure(runs, field: str, symbol: str, path: Path, title: str, rate_unit: str = ""):
    fig, (ax, axn) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    for j, (run_label, ts) in enumerate(runs):
        data = getattr(ts, field)
        names = _z_names(ts, data.shape[1])
        for i in range(data.shape[1]):
            unit = Z_UNITS.get(names[i], "")
            unit = f"{unit}{rate_unit}" if unit else ""
            what = (Z_RATE_LABELS if rate_unit else Z_LABELS).get(names[i], f"component {i + 1} ({names[i]})")
            ax.plot(ts.t, data[:, i], color=COLORS[i % len(COLORS)], ls=LINESTYLES[j % len(LINESTYLES)], lw=1.4,
                    label=_label(run_label, f"{what} [{unit}]" if unit else what))
        norm = np.linalg.norm(data, axis=1)
        axn.semilogy(ts.t, np.maximum(norm, 1e-300), color="k", ls=LINESTYLES[j % len(LINESTYLES)], lw=1.2,
                     label=_label(run_label, f"$\\|{symbol}\\|$"))
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_ylabel(f"${symbol}$ components (units in legend)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=9)
    axn.set_ylabel(f"$\\|{symbol}\\|$ (log scale)")
    axn.set_xlabel("t [s]")
    axn.grid(True, which="both", alpha=0.3)
    axn.legend(loc="upper right", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    return path


def plot_e1(runs, path, labels=None) -> Path:
    """Fig. 2: e1 = z_d - z per component, and ||e1|| on a log scale."""
    return _error_figure(_runs(runs, labels), "e1", "e_1", Path(path), r"Fig. 2: position tracking error $e_1 = z_d - z$")


def plot_e1_dot(runs, path, labels=None) -> Path:
    """Fig. 3: e1' = z_d' - z' per component, and its norm on a log scale."""
    return _error_figure(_runs(runs, labels), "e1_dot", r"\dot e_1", Path(path),
                         r"Fig. 3: velocity tracking error $\dot e_1 = \dot z_d - \dot z$", rate_unit="/s")


def plot_theta_hat_e_lambda(runs, path, labels=None) -> Path:
    """Fig. 4: the adaptive estimate Theta_hat (eq. 20) and e_lambda = lambda - lambda_d (eq. 12)."""
    runs = _runs(runs, labels)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for j, (run_label, ts) in enumerate(runs):
        ls = LINESTYLES[j % len(LINESTYLES)]
        ax1.plot(ts.t, ts.theta_hat, color="tab:purple", ls=ls, lw=1.4, label=_label(run_label, r"$\hat\Theta$"))
        for i in range(ts.multiplier_error.shape[1]):
            ax2.plot(ts.t, ts.multiplier_error[:, i], color=COLORS[i % len(COLORS)], ls=ls, lw=1.2,
                     label=_label(run_label, f"$e_{{\\lambda,{i + 1}}}$" if ts.multiplier_error.shape[1] > 1
                                  else r"$e_\lambda = \lambda - \lambda_d$"))
    ax1.set_ylabel(r"$\hat\Theta$ [-]")
    ax1.set_title(r"Fig. 4: adaptive estimate $\hat\Theta$ and multiplier error $e_\lambda$")
    ax2.set_ylabel(r"$e_\lambda$ [N]")
    ax2.set_xlabel("t [s]")
    ax2.axhline(0.0, color="0.6", lw=0.8)
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    return Path(path)


def plot_tau(runs, path, labels=None) -> Path:
    """Fig. 5: the control input tau, one panel per component (their units differ)."""
    runs = _runs(runs, labels)
    r = max(ts.tau.shape[1] for _, ts in runs)
    fig, axes = plt.subplots(r, 1, figsize=(8, 2.0 + 2.2 * r), sharex=True, squeeze=False)
    for j, (run_label, ts) in enumerate(runs):
        names = _input_names(ts, ts.tau.shape[1])
        for i in range(ts.tau.shape[1]):
            ax = axes[i, 0]
            unit = INPUT_UNITS.get(names[i], "")
            ax.plot(ts.t, ts.tau[:, i], color=COLORS[i % len(COLORS)], ls=LINESTYLES[j % len(LINESTYLES)], lw=1.2,
                    label=_label(run_label, INPUT_LABELS.get(names[i], f"$\\tau_{i + 1}$")))
            ax.set_ylabel(f"$\\tau_{i + 1}$ [{unit}]" if unit else f"$\\tau_{i + 1}$")
    axes[0, 0].set_title(r"Fig. 5: control input $\tau$")
    for ax in axes[:, 0]:
        ax.grid(True, alpha=0.3)
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.legend(loc="upper right", fontsize=9)
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    save_figure(fig, path)
    return Path(path)


def plot_paper_figures(runs, labels: Sequence[str] | None = None, out_dir=".") -> list:
    """Write fig2_e1.png, fig3_e1_dot.png, fig4_theta_hat_e_lambda.png, fig5_tau.png into out_dir
    (overlaid when given several runs) and return their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = _runs(runs, labels)
    return [plot_e1(runs, out_dir / FIGURE_FILES[0]), plot_e1_dot(runs, out_dir / FIGURE_FILES[1]),
            plot_theta_hat_e_lambda(runs, out_dir / FIGURE_FILES[2]), plot_tau(runs, out_dir / FIGURE_FILES[3])]


ROBUST_STATUS_FILE = "fig6_saturation_adaptation.png"


def has_robust_status(ts: Timeseries) -> bool:
    """True when the run carries the flags of the robust options (tau_saturated, adaptation_frozen)."""
    return any(getattr(ts, name) is not None and not np.all(np.isnan(getattr(ts, name)))
               for name in ("tau_saturated", "adaptation_frozen"))


def plot_robust_status(runs, path, labels=None) -> Path:
    """Theta_hat with the periods the dead zone froze it, and |tau| with the periods tau_limit saturated it."""
    runs = _runs(runs, labels)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for j, (run_label, ts) in enumerate(runs):
        ls = LINESTYLES[j % len(LINESTYLES)]
        ax1.plot(ts.t, ts.theta_hat, color="tab:blue", ls=ls, lw=1.2, label=_label(run_label, r"$\hat\Theta$"))
        _shade(ax1, ts.t, ts.adaptation_frozen, "tab:green", _label(run_label, "adaptation frozen (dead zone)"))
        names = _input_names(ts, ts.tau.shape[1])
        for i in range(ts.tau.shape[1]):
            unit = INPUT_UNITS.get(names[i], "")
            ax2.plot(ts.t, np.abs(ts.tau[:, i]), color=COLORS[i % len(COLORS)], ls=ls, lw=1.0,
                     label=_label(run_label, f"$|\\tau_{i + 1}|$ [{unit}]"))
        _shade(ax2, ts.t, ts.tau_saturated, "tab:red", _label(run_label, r"$\tau$ saturated (tau_limit)"))
    ax1.set(ylabel=r"$\hat\Theta$", title="robust options: adaptation frozen and saturation")
    ax2.set(xlabel="t [s]", ylabel=r"$|\tau_i|$ [N, N m]")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    return Path(path)


def _shade(ax, t, flags, color, label) -> None:
    """Shade the spans where flags > 0.5 (NaN: unknown, not shaded)."""
    if flags is None:
        return
    on = np.nan_to_num(np.asarray(flags, float)) > 0.5
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
    for n, (start, stop) in enumerate(zip(edges[::2], edges[1::2])):
        ax.axvspan(t[start], t[min(stop, len(t) - 1)], color=color, alpha=0.2, lw=0,
                   label=label if n == 0 else None)


def _plane_indices(names: list, pose=None) -> tuple:
    """Columns of q drawn in the plane: the model's pose coordinates, else x and y, else q1 and q2."""
    for x, y in ((pose or [None, None])[:2], ("x", "y")):
        if x in names and y in names:
            return names.index(x), names.index(y)
    return 0, min(1, len(names) - 1)


def plot_trajectory(runs, path, labels: Sequence[str] | None = None, stream=None) -> Path:
    """q against q_d in the plane (x across, horizontal; y downstream, vertical) with the stream
    C(x) drawn as arrows pointing downstream (when `stream` is given, e.g. model.stream)."""
    runs = _runs(runs, labels)
    fig, ax = plt.subplots(figsize=(7, 7))
    xs, ys = [], []
    for j, (run_label, ts) in enumerate(runs):
        names = list(ts.meta.get("coordinate_names") or ["y", "x", "theta"])
        ix, iy = _plane_indices(names, ts.meta.get("pose_coordinates"))
        ls = LINESTYLES[j % len(LINESTYLES)]
        ax.plot(ts.q[:, ix], ts.q[:, iy], color="tab:blue", ls=ls, lw=1.6, label=_label(run_label, "q (actual)"))
        if np.all(np.isfinite(ts.q_d)):
            ax.plot(ts.q_d[:, ix], ts.q_d[:, iy], color="tab:red", ls=ls, lw=1.2, alpha=0.8,
                    label=_label(run_label, "$q_d$ (desired, eq. 7)"))
        ax.plot(ts.q[0, ix], ts.q[0, iy], "o", color="tab:blue", ms=6)
        ax.plot(ts.q[-1, ix], ts.q[-1, iy], "s", color="tab:blue", ms=6)
        xs += [ts.q[:, ix], ts.q_d[:, ix]]
        ys += [ts.q[:, iy], ts.q_d[:, iy]]
    xs = np.concatenate([x[np.isfinite(x)] for x in xs])
    ys = np.concatenate([y[np.isfinite(y)] for y in ys])
    xmin, xmax, ymin, ymax = xs.min(), xs.max(), ys.min(), ys.max()
    padx, pady = 0.1 * max(xmax - xmin, 1e-3) + 0.2, 0.1 * max(ymax - ymin, 1e-3) + 0.2
    xmin, xmax, ymin, ymax = xmin - padx, xmax + padx, ymin - pady, ymax + pady
    half = 0.5 * max(xmax - xmin, ymax - ymin)  # equal scales on both axes, square box
    xc, yc = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
    xmin, xmax, ymin, ymax = xc - half, xc + half, yc - half, yc + half
    if stream is not None:
        grid = 15
        gx, gy = np.meshgrid(np.linspace(xmin, xmax, grid), np.linspace(ymin, ymax, grid))
        c = np.array([[stream(float(v)) for v in row] for row in gx])
        cmax = float(np.max(np.abs(c))) or 1.0
        spacing = (ymax - ymin) / (grid - 1)
        ax.quiver(gx, gy, np.zeros_like(c), c, np.abs(c), cmap="Blues", clim=(-0.3 * cmax, cmax), alpha=0.7,
                  angles="xy", scale_units="xy", scale=cmax / (0.8 * spacing), pivot="mid", width=0.003)
        ax.text(0.02, 0.02, f"arrows: stream velocity C(x) (longest {cmax:.3g} m/s), {stream!r}",
                transform=ax.transAxes, fontsize=8, color="0.3")
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    unit = {"x": "x [m]", "y": "y [m]"}
    ax.set_xlabel("x [m] (across the river)" if stream is not None else unit.get(names[ix], names[ix]))
    ax.set_ylabel("y [m] (downstream)" if stream is not None else unit.get(names[iy], names[iy]))
    ax.set_aspect("equal", adjustable="box")
    ax.set_title("Trajectory in the plane (o start, square end)")
    caption = ("The controller tracks z (arc length s and heading), not the position q; "
               "$q_d$ is eq. (7) integrated along $z_d$ from $q_d(0)$.")
    if stream is not None:
        caption += ("\nThe stream carries the boat downstream: by design of the paper's z (s is measured "
                    "through the water), not a tracking failure.")
    fig.text(0.5, 0.01, caption, ha="center", va="bottom", fontsize=8, color="0.25", wrap=True)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=9)
    fig.tight_layout(rect=(0, 0.06, 1, 1))   # room for the caption
    save_figure(fig, path)
    return Path(path)
