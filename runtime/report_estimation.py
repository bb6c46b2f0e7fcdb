"""The Chapter 6 section of ``report.md``: the §6.5 experiment, Figs. 6.6–6.8, CRLB vs N."""

from __future__ import annotations

import numpy as np

from runtime.accuracy import monte_carlo
from runtime.estimate import estimate, force_accuracy, force_estimate
from runtime.loader import load
from runtime.plots import plot_crlb_scaling, plot_master_slave
from runtime.records import simulate_record
from runtime.scenario import load_scenario

#: Thesis §6.5 (6.36–6.37): true gains and the reported estimates (diagonals).
THESIS_TRUE = {"Kp": (1.69, 0.6), "Kd": (0.3, 0.01)}
THESIS_ESTIMATE = {"Kp": (1.71, 0.59), "Kd": (0.31, 0.0091)}
MC_NOT_RUN = "not run in a quick reproduce (`itogen check` runs it)"
ENTRY_LABELS = ("Kp11", "Kp21", "Kp12", "Kp22", "Kd11", "Kd21", "Kd12", "Kd22")


def _gain_table(est, label) -> list[str]:
    sp, sd = est.crlb_std()
    rows = []
    for name, K, S in (("Kp", est.Kp, sp), ("Kd", est.Kd, sd)):
        for j, joint in enumerate(("joint 1", "joint 3")):
            rows.append(f"| {label} | {name} {joint} | {THESIS_TRUE[name][j]} | "
                        f"{K[j, j]:.4g} ± {2 * S[j, j]:.2g} | {THESIS_ESTIMATE[name][j]} |")
    return rows


def section_estimation(report, ctx: dict) -> None:
    quick = ctx["quick"]
    out = ctx["out"] / "figures"
    gen = load("phantom_omni")
    sc = load_scenario("ch6", kind="ch6")
    lines = ["| record | gain | true (6.36) | ours ± 2 CRLB std | thesis's estimate (6.37) |",
             "|---|---|---|---|---|"]
    figures = []
    for samples in (20_000, 100_002):
        rec = simulate_record(gen, sc, samples=samples, seed=0)
        est = estimate(gen, rec, method="ls")
        lines += _gain_table(est, f"{samples / 1000:.0f} s")
        if samples == 20_000:
            W_hat = force_estimate(gen, rec, est)["W_hat"]
            force = force_accuracy(W_hat, rec.truth["W"][:, 2:])
            figures += plot_master_slave(rec, out, "ch6", W_hat)
            lin = estimate(gen, rec, method="linearized")
            lin_shift = np.abs(lin.kappa - est.kappa) / np.sqrt(np.diag(est.crlb))
    lengths, crlb_std, mc_std = _scaling(gen, sc, quick)
    figures.append(plot_crlb_scaling(lengths, crlb_std, mc_std, out, "ch6_crlb_vs_N",
                                     ENTRY_LABELS))
    needed = _record_for_one_percent(gen)
    noisy = _thesis_noise(gen)
    mc_check = next((c for c in ctx.get("checks", []) if c.name == "mle_monte_carlo_efficiency"),
                    None)
    figure_lines = "\n".join(f"![{p.stem}](figures/{p.name})" for p in figures)
    report.add("Chapter 6: master–slave estimation of the PD gains and the environment force", f"""
Simulation (not hardware) of identical master and slave Phantom Omni models, the slave's exact
discrete model (6.9), thesis gains Kp = diag(1.69, 0.6), Kd = diag(0.3, 0.01) (acceleration
units), σ_E = 1e-4 N·m·s^½ (scenario `ch6`; the thesis's "covariance 0.01" read as σ_E² gives
{noisy}). Our estimates are the exact conditional MLE (6.29) with the jointly estimated σ_E; the
thesis does not state its record length.

{chr(10).join(lines)}

Environment force, 20 s record: RMS(Ŵ − W) = {force['rms_error']:.3g} (W has unit variance),
correlation of Ŵ with W = {', '.join(f'{c:.6f}' for c in force['correlation'])} (joints 1, 3).
The thesis's linearised estimator (6.13–6.24) on the same record differs from the exact MLE by
up to {lin_shift.max():.2f} CRLB standard deviations (its O(δq) bias).

**Finding: with the thesis's Kd[3,3] = 0.01 the slave's own discrete model (6.9) is unstable**
(check `ch6_thesis_gains_discrete_slave_unstable`): the discretisation adds a negative damping
≈ ω²Δ ≈ 0.083 s⁻¹ on joint 3, larger than Kd = 0.01, so δq grows e-fold every ~27 s and the
stationary covariance behind the asymptotic CRLB (6.55) does not exist. Records here are at most
100 s; the scenario `ch6-long` (Kd[3,3] = 0.2) is stable and used for long records.

Monte Carlo efficiency: {mc_check.detail if mc_check else MC_NOT_RUN}.

Record length for 1 % accuracy (one CRLB standard deviation = 1 % of the gain), from the
observed CRLB of a 200 s `ch6-long` record scaled as 1/N: {needed}. SPEC §7.3's rule
var(Kp) ≈ 2 Kp Kd / T is the bound of a unit-mass oscillator of stiffness Kp; on joint 3 gravity
adds the stiffness k_g = −Ψ₁₁ ≈ α7/α6, so the bound is 2 (Kp + k_g) Kd / T — the "generalised
rule" above — and a 1 % Kp on joint 3 needs far longer records than the rule says.

{figure_lines}
""")


def _scaling(gen, sc, quick):
    """CRLB std and Monte Carlo std of every entry for several record lengths (thesis gains)."""
    lengths = np.array([10_002, 30_002, 100_002])
    trials = 30 if quick else 100
    crlb_std, mc_std = [], []
    for N in lengths:
        mc = monte_carlo(gen, sc, trials=trials, samples=int(N), base_seed=5000, progress=False)
        crlb_std.append(np.sqrt(mc["crlb_var"]))
        mc_std.append(mc["kappa"].std(axis=0, ddof=1))
    return lengths, np.array(crlb_std), np.array(mc_std)


def _record_for_one_percent(gen) -> str:
    sc = load_scenario("ch6-long", kind="ch6")
    rec = simulate_record(gen, sc, samples=200_002, seed=11)
    est = estimate(gen, rec, method="ls")
    sp, _ = est.crlb_std()
    n, dt, g = gen.n, rec.dt, sc.data["gains"]
    A, _ = gen.slave_error_model(np.asarray(sc.data["master"]["offset"]), np.zeros(n),
                                 np.array(g["Kp"]), np.array(g["Kd"]), dt, sc.data["sigma_e"],
                                 gen.theta_nominal)
    A = np.array(A)
    parts = []
    for j, joint in enumerate(("joint 1", "joint 3")):
        Kp, Kd = g["Kp"][j][j], g["Kd"][j][j]
        N = rec.samples * (sp[j, j] / (0.01 * Kp)) ** 2
        rule = 2 * Kp * Kd / (0.01 * Kp) ** 2 / dt
        stiffness = -A[n + j, j] / dt                        # Kp − Ψ₁₁ of (6.44)
        general = 2 * stiffness * Kd / (0.01 * Kp) ** 2 / dt
        parts.append(f"Kp {joint}: N ≈ {N:.2g} samples ({N * dt:.3g} s); SPEC rule "
                     f"{rule:.2g}, generalised rule {general:.2g}")
    return "; ".join(parts)


def _thesis_noise(gen) -> str:
    sc = load_scenario("ch6-thesis-noise", kind="ch6")
    rec = simulate_record(gen, sc, seed=0)
    dq = rec.qs - rec.qm
    if not np.all(np.isfinite(dq)):
        return "a slave that diverges within the record"
    rms = np.sqrt(np.mean(dq**2, axis=1))
    return (f"a slave error of RMS {rms[0]:.2g} / {rms[1]:.2g} rad on joints 1 / 3 within "
            f"{rec.samples * rec.dt:.0f} s — far outside the linearisation of (6.13)")
