"""The figure of ``itogen force``: per joint, τ̂_ext of each estimator, the smoother's 2σ band,
and the truth when the record has it."""

from __future__ import annotations

from pathlib import Path

from itogen.runtime.core.plots import plt, save
from itogen.runtime.force.result import ForceResult


def plot_force(result: ForceResult, path: Path) -> Path:
    series, joints = result.series, result.joints
    t = series["t"]
    fig, axes = plt.subplots(len(joints), 1, figsize=(9, 2.2 * len(joints) + 0.6), sharex=True,
                             squeeze=False)
    smooth, sigma = series["smoother"]
    for j, ax in enumerate(axes[:, 0]):
        ax.fill_between(t, smooth[:, j] - 2 * sigma[:, j], smooth[:, j] + 2 * sigma[:, j],
                        color="C1", alpha=0.25, lw=0, label="smoother ±2σ")
        for name, colour in (("mo_diff", "C2"), ("mo_ekf", "C4"), ("ekf", "C0"),
                             ("smoother", "C1")):
            ax.plot(t, series[name][0][:, j], color=colour, lw=0.8, label=name)
        if series["truth"] is not None:
            ax.plot(t, series["truth"][:, j], "k--", lw=0.8, label="truth")
        ax.set_ylabel(f"τ_ext {joints[j]} [N·m]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=6, loc="upper left")
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"{result.model}: external joint torque")
    return save(fig, path)


def plot_lag(result: ForceResult, path: Path) -> Path:
    """Against the record's truth: the contact error and the free-motion false torque of the
    online estimate at each lag, the full smoother at the right, the momentum observer on
    differenced encoders as a line."""
    rows = result.errors["by_lag"]
    lags = [r["lag_s"] for r in rows if r["lag_s"] is not None]
    full = next(r for r in rows if r["lag_s"] is None)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    x = [1e3 * lag for lag in lags]
    for ax, key, label in ((axes[0], "relative_rms_contact", "contact error (relative RMS)"),
                           (axes[1], "rms_false_force_free", "false torque in free motion [N·m]")):
        values = [r.get(key) for r in rows if r["lag_s"] is not None]
        if any(v is None for v in values):
            ax.set_axis_off()
            continue
        ax.plot(x, values, "o-", color="C0", label="online (fixed lag)")
        ax.axhline(full[key], color="C1", ls="--", label="full smoother")
        mo = result.errors["mo_diff"].get(key)
        if mo is not None:
            ax.axhline(mo, color="C2", ls=":", label="momentum observer (differenced)")
        ax.set_xlabel("lag [ms]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{result.model}: the online estimate against its lag")
    return save(fig, path)
