"""Figures of closed-loop runs: the thesis's Figs. 4.6–4.17 for our simulations, the gains, and
the velocity signals of §4.4 (i).

Each time-series figure shows the whole run beside the thesis's zoomed windows: (a) the
transient, (b) a window of the steady part. A run that diverges is drawn up to the sample where
it did, and its title says when and why.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from itogen.runtime.control.simulate import DIVERGED_Q, TRANSIENT_S, divergence_text
from itogen.runtime.control.velocity import SIGNALS
from itogen.runtime.core.plots import joint_labels, plt, save

#: The zoomed windows of Figs. 4.6–4.13: (a) the transient, (b) one reference period later [s].
WINDOWS = (("(a) transient", 0.0, TRANSIENT_S), ("(b) steady", 5.0, 5.0 + TRANSIENT_S))
#: The short window of the gain figure, in which sample-to-sample switching is visible [s].
GAIN_WINDOW = (5.0, 5.03)


def divergence_time(run) -> float | None:
    """When the run diverged: as the simulation recorded it (``run.divergence``), else the
    first time |q| exceeds ``DIVERGED_Q`` or the state is not finite (None: never)."""
    if run.divergence is not None:
        return run.divergence["t"]
    n = run.x.shape[0] // 2
    with np.errstate(invalid="ignore"):
        bad = ~np.all(np.isfinite(run.x), axis=0) | np.any(np.abs(run.x[:n]) > DIVERGED_Q, axis=0)
    return float(run.t[np.argmax(bad)]) if bad.any() else None


def _shown(run):
    """Samples drawn (up to divergence) and the title's suffix."""
    t_div = divergence_time(run)
    if t_div is None:
        return slice(None), ""
    text = (divergence_text(**run.divergence) if run.divergence is not None
            else f"diverged at t = {t_div:.3g} s (|q| > {DIVERGED_Q:g} rad)")
    return run.t <= t_div, f" — {text}"


def _columns(run, shown):
    """(label, mask) of the whole run and of the zoomed windows that hold drawn samples."""
    t = run.t[shown]
    cols = [("whole run", np.ones(t.size, bool))]
    for label, lo, hi in WINDOWS:
        mask = (t >= lo) & (t <= hi)
        if mask.any():
            cols.append((f"{label}, {lo:g}–{hi:g} s", mask))
    return t, cols


def plot_tracking(run, path: Path, title: str) -> Path:
    """Desired, actual and estimated position and velocity (Figs. 4.6–4.9, 4.12–4.15).

    The estimate is drawn wide and light under the actual trajectory, so both stay visible
    where they coincide; the desired trajectory is dashed on top."""
    n = run.x.shape[0] // 2
    shown, suffix = _shown(run)
    t, cols = _columns(run, shown)
    x, x_d, x_hat = run.x[:, shown], run.x_d[:, shown], run.x_hat[:, shown]
    fig, axes = plt.subplots(2 * n, len(cols), figsize=(4.6 * len(cols), 2.3 * 2 * n),
                             squeeze=False)
    for j, label in enumerate(joint_labels(n)):
        for r, (off, unit) in enumerate(((0, "[rad]"), (n, "[rad/s]"))):
            row = 2 * j + r
            for c, (_, m) in enumerate(cols):
                ax = axes[row, c]
                ax.plot(t[m], x_hat[off + j, m], color="tab:orange", lw=2.6, alpha=0.45,
                        label="estimated")
                ax.plot(t[m], x[off + j, m], color="tab:blue", lw=0.9, label="actual")
                ax.plot(t[m], x_d[off + j, m], "k--", lw=0.9, label="desired")
                ax.grid(alpha=0.3)
            axes[row, 0].set_ylabel(f"{label} {'position' if r == 0 else 'velocity'}\n{unit}")
    for c, (label, _) in enumerate(cols):
        axes[0, c].set_title(label, fontsize=9)
        axes[-1, c].set_xlabel("t [s]")
    axes[0, 0].legend(loc="best", fontsize=7)
    fig.suptitle(title + suffix)
    return save(fig, path)


def plot_errors(run, path: Path, title: str) -> Path:
    """Tracking errors q − q_d, q̇ − q̇_d (Figs. 4.10–4.11, 4.16–4.17): mrad while they are below
    1 rad, rad otherwise (a diverged run)."""
    n = run.x.shape[0] // 2
    shown, suffix = _shown(run)
    t, cols = _columns(run, shown)
    e = (run.x - run.x_d)[:, shown]
    big = np.nanmax(np.abs(e[:n])) > 1.0
    scale, unit = (1.0, "rad") if big else (1e3, "mrad")
    fig, axes = plt.subplots(2 * n, len(cols), figsize=(4.6 * len(cols), 2.2 * 2 * n),
                             squeeze=False)
    for j, label in enumerate(joint_labels(n)):
        for c, (_, m) in enumerate(cols):
            axes[2 * j, c].plot(t[m], scale * e[j, m], lw=0.7)
            axes[2 * j + 1, c].plot(t[m], e[n + j, m], lw=0.7, color="tab:green")
            for ax in axes[2 * j:2 * j + 2, c]:
                ax.grid(alpha=0.3)
        axes[2 * j, 0].set_ylabel(f"{label} q − q_d\n[{unit}]")
        axes[2 * j + 1, 0].set_ylabel(f"{label} q̇ − q̇_d\n[rad/s]")
    for c, (label, _) in enumerate(cols):
        axes[0, c].set_title(label, fontsize=9)
        axes[-1, c].set_xlabel("t [s]")
    fig.suptitle(title + suffix)
    return save(fig, path)


def plot_gains(run, path: Path, title: str, *, torque_units: bool = False) -> Path:
    """Entries of Kp [s⁻²] and Kd [s⁻¹] (acceleration units of computed torque, eq. 3.32; the
    workbook PD: ``torque_units``, N·m/rad and N·m·s/rad) over the whole run and over a 30 ms
    window whose markers show each sample — a law that switches sign every sample fills the
    whole-run panel with a solid band."""
    n = run.x.shape[0] // 2
    shown, suffix = _shown(run)
    t = run.t[shown]
    lo, hi = GAIN_WINDOW
    window = (t >= lo) & (t <= hi)
    if not window.any():                                   # diverged before the window
        window = t <= t[0] + (hi - lo)
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.4), squeeze=False)
    units = ("N·m/rad", "N·m·s/rad") if torque_units else ("s⁻²", "s⁻¹")
    for c, (K, name, unit) in enumerate(((run.Kp, "Kp", units[0]), (run.Kd, "Kd", units[1]))):
        K = K[:, shown]
        for k in range(n * n):
            lbl = f"{name}[{k % n + 1},{k // n + 1}]"
            axes[0, c].plot(t, K[k], lw=0.7, label=lbl)
            axes[1, c].plot(t[window], K[k, window], ".-", lw=0.6, ms=3, label=lbl)
        axes[0, c].set_title(f"{name}, whole run", fontsize=9)
        axes[1, c].set_title(f"{name}, {t[window][0]:.3g}–{t[window][-1]:.3g} s "
                             "(one marker per sample)", fontsize=9)
        for ax in axes[:, c]:
            ax.set_ylabel(f"{name} [{unit}]")
            ax.set_xlabel("t [s]")
            ax.grid(alpha=0.3)
        axes[0, c].legend(fontsize=7, loc="best")
    fig.suptitle(title + suffix)
    return save(fig, path)


def plot_velocity_signals(run, signals: dict, path: Path, title: str) -> Path:
    """Error of each velocity signal of :data:`runtime.control.velocity.SIGNALS` against the true
    velocity: one row per signal on its own scale (they differ by 25×), one column per joint
    and zoomed window; each panel states the RMS and the peak |error| it shows."""
    n = run.x.shape[0] // 2
    cols = [(j, label, lo, hi) for j in range(n) for label, lo, hi in WINDOWS]
    fig, axes = plt.subplots(len(SIGNALS), len(cols), figsize=(3.6 * len(cols),
                             2.1 * len(SIGNALS)), squeeze=False, sharey="row", sharex="col")
    for r, (name, (short, _)) in enumerate(SIGNALS.items()):
        for c, (j, wlabel, lo, hi) in enumerate(cols):
            m = (run.t >= lo) & (run.t <= hi)
            e = signals[name][j, m] - run.x[n + j, m]
            ax = axes[r, c]
            ax.plot(run.t[m], e, lw=0.6, color=f"C{r}")
            ax.text(0.02, 0.95, f"RMS {np.sqrt(np.mean(e**2)):.3g}, peak {np.abs(e).max():.3g}",
                    transform=ax.transAxes, fontsize=7, va="top")
            ax.grid(alpha=0.3)
            if r == 0:
                ax.set_title(f"{joint_labels(n)[j]}, {wlabel}", fontsize=8)
        axes[r, 0].set_ylabel(f"{short}\nerror [rad/s]", fontsize=8)
    for c in range(len(cols)):
        axes[-1, c].set_xlabel("t [s]")
    fig.suptitle(title)
    return save(fig, path)


def run_figure_paths(run, out: Path, stem: str) -> list[Path]:
    """The files :func:`plot_run` writes for ``run``: its tracking and error figures, and its
    gains unless they are constant (``fixed``, ``workbook``: a figure of flat lines)."""
    constant = bool(np.all(run.Kp == run.Kp[:, :1]) and np.all(run.Kd == run.Kd[:, :1]))
    kinds = ("tracking", "errors") if constant else ("tracking", "errors", "gains")
    return [Path(out) / f"{stem}_{kind}.png" for kind in kinds]


def plot_run(run, out: Path, stem: str, note: str = "", *, law: str = "") -> list[Path]:
    """The figures of :func:`run_figure_paths` into ``out``; returns their paths. ``note`` is
    added to every title (e.g. which noise realisation)."""
    paths = run_figure_paths(run, out, stem)
    paths[0].parent.mkdir(parents=True, exist_ok=True)
    with np.errstate(all="ignore"):
        plot_tracking(run, paths[0], f"{stem}: tracking{note}")
        plot_errors(run, paths[1], f"{stem}: tracking errors{note}")
        if len(paths) == 3:
            plot_gains(run, paths[2], f"{stem}: feedback gains{note}",
                       torque_units=law == "workbook")
    return paths


def plot_contact(summary: dict, series: dict, path: Path, joints: list[str]) -> Path:
    """The contact run: the link's penetration and the normal force, and τ_ext per joint."""
    t = series["t"]
    normal = np.asarray(summary["surface"]["normal"]) @ series["force"]
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a.plot(t, 1e3 * series["depth"][0], color="C0", label="penetration δ [mm]")
    a.set_ylabel("δ [mm]")
    a.axhline(0, color="k", lw=0.5)
    a2 = a.twinx()
    a2.plot(t, normal, color="C3", label="normal force [N]")
    a2.set_ylabel("f_n [N]")
    a.set_title(f"{summary['link']} on the surface ({summary['law']}, seed {summary['seed']})")
    for j, name in enumerate(joints):
        b.plot(t, series["tau_ext"][j], label=name)
    b.set_ylabel("τ_ext [N·m]")
    b.set_xlabel("t [s]")
    b.legend(fontsize=7, ncol=4)
    return save(fig, path)
