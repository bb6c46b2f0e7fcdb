"""The Chapter 5 section of ``report.md``: sensitivity, bounds and worst case."""

from __future__ import annotations

from runtime.checks_sensitivity import TRIALS


def section_sensitivity(report, ctx: dict) -> None:
    title = "Chapter 5: sensitivity and robustness of the mean-square error"
    if ctx["quick"]:
        report.add(title, "Not run in a quick reproduce (it compiles ~6 MB of generated C on "
                          "first use); `itogen reproduce` or `itogen sensitivity` runs it.")
        return
    from runtime.sensitivity_run import run_sensitivity

    r = run_sensitivity("test-a", law="fixed", trials=TRIALS, out=str(ctx["out"] / "figures"),
                        progress=False)
    t, mc, wc, c = r["terms"], r["mse_monte_carlo"], r["worst_case"], r["bound_constants"]
    ratio = r["bound_terms"] / r["mse_predicted"]
    eig_printed = r["A_printed_max_real_eigenvalue"]
    corner = ", ".join(f"{p:+.2f}" for p in wc["box_position"])
    report.add(title, f"""
Simulation, Test A, fixed computed-torque gains, CD-EKF; the *perturbed case* has ω0 + 10 %
and the robot's θ at the upper corner of Table 4.2's box (the controller keeps the nominal θ).
ξ = [x − x̂; x − x_d]; E‖ξ‖² is averaged over t ≥ 1 s. Predicted from the exact linearisation
of one closed-loop sample by CasADi (Σ_(k+1) = Φ Σ Φᵀ + Γ Γᵀ along the noise-free perturbed
trajectory, plus the squared mean error):

| quantity | value |
|---|---|
| predicted E‖ξ‖² | {r['mse_predicted']:.5g} |
| X1 (noise, nominal gains) | {t['X1']:.4g} |
| X2 (first order in the gain change, by AD) | {t['X2']:.4g} |
| X3 (higher order) | {t['X3']:.4g} |
| X4 (mean error: δθ and tracking bias) | {t['X4']:.4g} |
| Monte Carlo ({mc['trials']} runs) | {mc['mean']:.5g} ± {mc['std_of_mean']:.2g} |
| AD gradient vs central differences | {r['grad_check_max_rel_error']:.2g} (max relative error) |
| term-wise bound (5.24–5.27) | {r['bound_terms']:.3g} |
| printed bound (5.28) | {r['bound_printed']:.3g} |

**The bounds hold but say nothing**: both exceed the value by ~{ratio:.0e}.
Their constants from the exact A along the trajectory are α0 = {c['alpha0']:.3g} s⁻¹,
d = {c['d']:.0f} (eigenvector condition number, entering as d² and d³), g0 = {c['g0']:.3g},
ψ0 = {c['psi0']:.3g}; the gain term ‖δA‖² d³ g0²/α0² dominates. The printed (5.28) also
mixes powers (g0 vs g0², g0³ vs g0², α0² vs α0³) relative to its own (5.24–5.27).

**The printed drift matrix A_t (5.9) is not the linearised closed loop.** Its Frobenius
distance to the exact one is only {r['A_printed_vs_exact_rel']:.2%} (both are dominated by the
same large entries), but its eigenvalues have real parts up to +{eig_printed:.3g} s⁻¹ —
unstable — while the exact closed loop has all real parts ≤ −{r['A_exact_alpha0']:.3g} s⁻¹.
The unstable part is the block −psi_jac − K̃ acting on k: computed torque cancels the robot's
dynamics, so the exact k-block is close to [[0, I], [−Kp, −Kd]] (checked numerically).

Worst case over the ± box (IPOPT on the steady-state E‖ξ‖² at rest): θ at box positions
{corner} (−1 = lower bound); predicted {wc['mse_predicted']:.5g} vs nominal
{wc['mse_nominal_predicted']:.5g}; confirmed by simulation at that θ:
{wc['mse_simulated']:.5g} ± {wc['mse_simulated_std_of_mean']:.2g}.

![sensitivity](figures/sensitivity_test-a_fixed.png)
""")
