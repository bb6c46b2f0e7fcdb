"""PNG figures of closed-loop runs: the thesis's Figs. 4.6–4.17 for our simulations, and gains."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the headless backend)
import numpy as np  # noqa: E402

JOINT_LABELS = ("joint 1", "joint 3")


def _labels(n):
    return JOINT_LABELS if n == 2 else tuple(f"joint {i + 1}" for i in range(n))


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_tracking(run, path: Path, title: str) -> Path:
    """Desired, actual and estimated position and velocity per joint (Figs. 4.6–4.9, 4.12–4.15)."""
    n = run.x.shape[0] // 2
    fig, axes = plt.subplots(2, n, figsize=(5.5 * n, 6), sharex=True, squeeze=False)
    for j, label in enumerate(_labels(n)):
        for row, (off, unit) in enumerate(((0, "position [rad]"), (n, "velocity [rad/s]"))):
            ax = axes[row, j]
            ax.plot(run.t, run.x_d[off + j], "k--", lw=1.2, label="desired")
            ax.plot(run.t, run.x[off + j], lw=1.0, label="actual")
            ax.plot(run.t, run.x_hat[off + j], lw=0.8, alpha=0.8, label="estimated")
            ax.set_ylabel(f"{label} {unit}")
            ax.grid(alpha=0.3)
        axes[1, j].set_xlabel("t [s]")
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def plot_errors(run, path: Path, title: str) -> Path:
    """Position and velocity tracking errors q − q_d per joint (Figs. 4.10–4.11, 4.16–4.17)."""
    n = run.x.shape[0] // 2
    e = run.x - run.x_d
    fig, axes = plt.subplots(2, n, figsize=(5.5 * n, 5), sharex=True, squeeze=False)
    for j, label in enumerate(_labels(n)):
        axes[0, j].plot(run.t, e[j] * 1e3, lw=0.8)
        axes[0, j].set_ylabel(f"{label} position error [mrad]")
        axes[1, j].plot(run.t, e[n + j], lw=0.8)
        axes[1, j].set_ylabel(f"{label} velocity error [rad/s]")
        axes[1, j].set_xlabel("t [s]")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)


def plot_gains(run, path: Path, title: str) -> Path:
    """Entries of Kp and Kd over time (column-major, as the generated outputs)."""
    n = run.x.shape[0] // 2
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharex=True)
    for ax, K, name in ((axes[0], run.Kp, "Kp"), (axes[1], run.Kd, "Kd")):
        for k in range(n * n):
            ax.plot(run.t, K[k], lw=0.8, label=f"{name}[{k % n + 1},{k // n + 1}]")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(title)
    return _save(fig, path)


def plot_run(run, out: Path, stem: str) -> list[Path]:
    """All figures of one run into ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with np.errstate(all="ignore"):
        return [
            plot_tracking(run, out / f"{stem}_tracking.png", f"{stem}: tracking (simulation)"),
            plot_errors(run, out / f"{stem}_errors.png", f"{stem}: tracking errors (simulation)"),
            plot_gains(run, out / f"{stem}_gains.png", f"{stem}: feedback gains (simulation)"),
        ]

