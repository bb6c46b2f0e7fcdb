"""The Chapter 5 figure: E‖ξ‖² against gain and parameter perturbation, and the bounds."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from itogen.runtime.core.plots import plt, save

MSE_UNITS = "E‖ξ‖², t ≥ 1 s [rad² + (rad/s)²: SI units of ξ, squared]"
#: (reading of d, which bound, style): the hidden line is drawn on top, thinner and dashed.
BOUND_LINES = (("corrected_d", "sum", dict(color="C1", lw=2.6)),
               ("corrected_d", "printed", dict(color="k", lw=1.0, ls="--")),
               ("printed_d", "sum", dict(color="C2", lw=2.6)),
               ("printed_d", "printed", dict(color="C3", lw=1.0, ls="--")))
D_LABEL = {"corrected_d": "d = κ(V)", "printed_d": "d = matrix size"}
BOUND_LABEL = {"sum": "term-wise (5.24)+…+(5.27)", "printed": "(5.28) as printed"}


def plot_sensitivity(data: dict, path: Path) -> Path:
    """Top: predicted E‖ξ‖² and Monte Carlo (mean ± std of mean) against the gain scale and
    θ's position in its ± box, each through the perturbed case (★). Bottom: each bound divided
    by the predicted value (1 = the bound is tight; below 1 it fails)."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 8), sharex="col")
    point = data["perturbed"]
    for col, key, label, x_point in ((0, "gain", "ω0 / nominal ω0 [-] (ζ0 fixed)",
                                      point["gain"]),
                                     (1, "theta", "θ = θ₀ + s · half-width: s [-]",
                                      point["position"])):
        panel, top, bottom = data[key], axes[0, col], axes[1, col]
        x, curve = np.asarray(panel["x"]), np.asarray(panel["predicted"])
        top.plot(x, curve, lw=1.6, label="predicted (exact linearisation)")
        for i, (xm, values) in enumerate(panel["mc"]):
            values = np.asarray(values)
            top.errorbar(xm, values.mean(), yerr=values.std(ddof=1) / np.sqrt(values.size),
                         fmt="o", color="k", ms=4, capsize=3,
                         label=f"Monte Carlo ({values.size} runs, ± std of mean)" if i == 0
                         else None)
        top.plot(x_point, point["mse"], "*", color="C3", ms=13, zorder=5,
                 label="perturbed case (the table's)")
        top.set_ylabel(MSE_UNITS, fontsize=8)
        top.set_title(panel["title"], fontsize=9)
        top.grid(alpha=0.3)
        for d_key, which, style in BOUND_LINES:
            ratio = np.asarray(panel["bounds"][d_key][which]) / curve
            bottom.semilogy(x, ratio, label=f"{BOUND_LABEL[which]}, {D_LABEL[d_key]}", **style)
            bottom.plot(x_point, point["bounds"][d_key][which] / point["mse"], "*",
                        color=style["color"], ms=11, zorder=5)
        for d_key in ("corrected_d", "printed_d"):
            value = point["bounds"][d_key]["sum"]
            bottom.annotate(f"term-wise bound {value:.3g} ({D_LABEL[d_key]})",
                            (x_point, value / point["mse"]),
                            xytext=(-8, -14), textcoords="offset points", ha="right", fontsize=7)
        bottom.axhline(1.0, color="0.4", lw=1.0, ls=":",
                       label="bound = predicted value (below: the bound fails)")
        bottom.set_ylabel("bound / predicted E‖ξ‖² [-]")
        bottom.set_xlabel(label)
        bottom.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=8)
    axes[1, 0].legend(fontsize=7, loc="lower left",
                      title="dashed on top of solid where they coincide; ★ = the table's bound",
                      title_fontsize=7)
    fig.suptitle(f"Mean-square error of ξ = [x − x̂; x − x_d] and the Chapter 5 bounds "
                 f"(simulation, {data['label']}); bound constants at the perturbed case")
    return save(fig, path)
