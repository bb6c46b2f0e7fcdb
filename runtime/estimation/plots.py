"""PNG figures of Chapter 6: master–slave records, the environment force, the CRLB against N."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from itogen.runtime.core.plots import joint_labels, plt, save

#: Samples of W drawn sample by sample in the force figure (0.1 s at Δ = 1 ms).
FORCE_WINDOW = 100


def plot_master_slave(record, out: Path, stem: str, W_hat=None,
                      samples: int = 20_000) -> list[Path]:
    """Figs. 6.6–6.8 for our records: master and slave joints and their difference δq; the
    estimated against the true environment force (normalised W), and Ŵ − W over the record.
    The first ``samples`` samples are shown."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n, k = record.n, min(samples, record.samples)
    t = (record.t if record.t is not None else np.arange(record.samples) * record.dt)[:k]
    labels = joint_labels(n)
    dq = 1e3 * (record.qs[:, :k] - record.qm[:, :k])
    fig, axes = plt.subplots(2, n, figsize=(5.5 * n, 5.2), sharex=True, squeeze=False)
    for j in range(n):
        # The slave under the master: they differ by δq (lower panel), invisible at this scale.
        axes[0, j].plot(t, record.qs[j, :k], lw=2.2, alpha=0.6, label="slave q_s")
        axes[0, j].plot(t, record.qm[j, :k], "k--", lw=0.8, label="master q_m")
        axes[0, j].set_ylabel(f"{labels[j]} angle [rad]")
        axes[0, j].set_title(f"{labels[j]}: max |q_s − q_m| = {np.abs(dq[j]).max():.3g} mrad",
                             fontsize=9)
        axes[1, j].plot(t, dq[j], lw=0.8)
        axes[1, j].set_ylabel(f"{labels[j]} δq = q_s − q_m [mrad]")
        axes[1, j].set_xlabel("t [s]")
        axes[1, j].set_xlim(t[0], t[-1])
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
    for ax in axes[0]:
        _headroom(ax)
        ax.legend(fontsize=8, loc="upper center", ncol=2)
    fig.suptitle(f"{stem}: master and slave trajectories (simulation)")
    paths = [save(fig, out / f"{stem}_trajectories.png")]
    if W_hat is not None and record.truth is not None:
        paths.append(_plot_force(record, out / f"{stem}_force.png", stem, W_hat, k))
    return paths


def _plot_force(record, path: Path, stem: str, W_hat, k: int) -> Path:
    """W and Ŵ over the first ``FORCE_WINDOW`` samples (Ŵ dashed on top of W, markers on
    both), with τ_E = σ_E W / √Δ on the right axis; Ŵ − W over the first ``k`` samples."""
    n, dt = record.n, record.dt
    W = record.truth["W"][:, 2:]                  # W[:, k] drives q_s[k]; Ŵ starts at k = 2
    t = (2 + np.arange(W.shape[1])) * dt
    m, k = min(FORCE_WINDOW, W.shape[1]), min(k - 2, W.shape[1])
    scale = record.truth["sigma_e"] / np.sqrt(dt)   # τ_E [N·m] per unit of W
    labels = joint_labels(n)
    fig, axes = plt.subplots(2, n, figsize=(5.5 * n, 5.4), squeeze=False)
    for j in range(n):
        ax = axes[0, j]
        gap = np.abs(W_hat[j, :m] - W[j, :m]).max()
        ax.plot(t[:m], W[j, :m], "k-", marker="o", ms=3.5, mfc="none", lw=1.0, label="true W")
        ax.plot(t[:m], W_hat[j, :m], "--", color="tab:orange", marker=".", ms=3, lw=0.9,
                label=f"estimated Ŵ (max |Ŵ − W| here: {gap:.2g})")
        ax.set_xlim(t[0], t[m - 1])
        ax.set_ylabel(f"{labels[j]} W [–] (normalised)")
        ax.set_xlabel("t [s]")
        right = ax.secondary_yaxis("right", functions=(lambda w: w * scale,
                                                       lambda tau: tau / scale))
        right.set_ylabel("τ_E = σ_E W / √Δ [N·m]")
        _headroom(ax)
        ax.legend(fontsize=7, loc="upper center", ncol=2)
        ax.set_title(f"{labels[j]}: first {m} samples", fontsize=9)
        err = axes[1, j]
        err.plot(t[:k], W_hat[j, :k] - W[j, :k], lw=0.6)
        err.set_xlim(t[0], t[k - 1])
        err.set_ylabel(f"{labels[j]} Ŵ − W [–]")
        err.set_xlabel("t [s]")
        err.set_title(f"{labels[j]}: estimation error over {t[k - 1]:.0f} s", fontsize=9)
        for a in axes[:, j]:
            a.grid(alpha=0.3)
    fig.suptitle(f"{stem}: environment force W and its estimate Ŵ (6.31) (simulation)")
    return save(fig, path)


def _headroom(ax, share: float = 0.3) -> None:
    """Room above the data for a legend that would otherwise cover it."""
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + share * (hi - lo))


def plot_crlb_scaling(panels, out: Path, stem: str, labels, title: str) -> Path:
    """CRLB (lines) and Monte Carlo (dots) standard deviation of each κ entry against the
    record length N, log–log, one panel per scenario, with a slope −½ reference (std ∝ 1/√N).

    ``panels``: dicts with ``title``, ``lengths``, ``crlb_std``, ``mc_std`` (rows: lengths) and
    the fitted ``crlb_slope``, ``mc_slope`` per entry (shown in the legend); ``title``: what
    the figure shows (the slopes found)."""
    fig, axes = plt.subplots(1, len(panels), figsize=(6.4 * len(panels), 6.8), squeeze=False)
    for ax, p in zip(axes[0], panels):
        N = np.asarray(p["lengths"], float)
        for k, label in enumerate(labels):
            line, = ax.loglog(N, p["crlb_std"][:, k], lw=1.2,
                              label=f"{label}: {p['crlb_slope'][k]:+.2f} / {p['mc_slope'][k]:+.2f}")
            ax.loglog(N, p["mc_std"][:, k], "o", color=line.get_color(), ms=4)
        top = np.max(p["crlb_std"][0])
        ax.loglog(N, 1.5 * top * (N / N[0]) ** -0.5, "k:", lw=1.6, label="slope −½ (∝ 1/√N)")
        ax.set_xlabel("record length N [samples] (Δ = 1 ms)")
        ax.set_ylabel("standard deviation of the estimate [Kp: s⁻², Kd: s⁻¹]")
        ax.set_title(p["title"], fontsize=9)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, ncol=3, title="entry: slope CRLB / Monte Carlo", title_fontsize=7,
                  loc="upper center", bbox_to_anchor=(0.5, -0.13))
    fig.suptitle(title)
    return save(fig, Path(out) / f"{stem}.png")
