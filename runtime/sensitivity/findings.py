"""Inventory finders of the thesis's chapter 5: the sensitivity terms and the bounds (5.24–5.29)
(data: the sensitivity capability's results by law,
:class:`~runtime.sensitivity.report.SensitivityResults`, and the checks).
"""

from __future__ import annotations

import numpy as np

from itogen.runtime.report.finders import (
    CONTRADICTED,
    QUALITATIVE,
    REPRODUCED,
    Finding,
    _check,
    _get,
    _verdict,
    finds,
)

# -- chapter 5 --------------------------------------------------------------------------------


def _sens(ctx, *path, law="fixed"):
    return _get(ctx, "sensitivity", "by_law", law, *path)


@finds("eq-5.1", "eq-5.23")
def _prediction(ctx):
    c = _check(ctx, "sensitivity_prediction_vs_monte_carlo")
    t = _sens(ctx, "terms")
    lyap = _sens(ctx, "not_defined", law="lyapunov").get("mse_predicted", "")
    return Finding(f"fixed gains, gains +10 % and θ at the box corner: X1…X4 = "
                   f"{', '.join(f'{t[k]:.3g}' for k in ('X1', 'X2', 'X3', 'X4'))}; "
                   f"{c.detail.split(':', 1)[-1].split(';')[0].strip()}"
                   + ("; not defined for the lyapunov law (its linearisation is unstable)"
                      if lyap else ""), _verdict(c.passed))


@finds("eq-5.9")
def _printed_A(ctx):
    eig = _sens(ctx, "A_printed_max_real_eigenvalue")
    alpha0 = _sens(ctx, "A_exact_alpha0")
    return Finding(f"the printed A_t has eigenvalues with real part up to {eig:+.3g} s⁻¹ "
                   f"(unstable); the exact linearised loop ≤ {-alpha0:.3g} s⁻¹",
                   CONTRADICTED if eig > 0 else REPRODUCED,
                   "its k-block −ψ̂′ − K̃ ignores that computed torque cancels the dynamics")


@finds("eq-5.11")
def _delta_phi(ctx):
    err = _sens(ctx, "grad_check_max_rel_error")
    return Finding(f"δφ = ∫φ δA φ: the prediction's derivative in the gains by reverse-mode AD "
                   f"= central differences to {err:.1g}", _verdict(err < 1e-5))


@finds("claim-5.5-alpha0")
def _phi_norm(ctx):
    phi = _sens(ctx, "phi_norm_check")
    d = _sens(ctx, "bound_constants", "d")
    return Finding(f"α0 = {_sens(ctx, 'A_exact_alpha0'):.3g} s⁻¹ exists for the exact A, but "
                   f"max ‖Φ(t,τ)‖ e^(α0(t−τ)) = {phi['worst_ratio']:.3g} (at t − τ = "
                   f"{1e3 * phi['at_lag_s']:.0f} ms), not ≤ 1; ≤ κ(V) = {d:.0f}",
                   _verdict(phi["holds_printed"]), "A is not normal")


def _bound_finding(ctx, index: int, name: str) -> Finding:
    printed, corrected = _sens(ctx, "bounds_printed_d"), _sens(ctx, "bounds_corrected_d")
    value = abs(_sens(ctx, "terms")[name])
    parts = [f"{b['terms_5_24_to_5_27'][index] / value:.2g}× {name} with d = {b['d']:.0f} "
             f"({'holds' if b['each_term_holds'][name] else 'fails'})"
             for b in (printed, corrected)]
    holds = printed["each_term_holds"][name] and corrected["each_term_holds"][name]
    return Finding("; ".join(parts), QUALITATIVE if holds else CONTRADICTED,
                   "holds here, vacuously, but its derivation assumes ‖Φ‖ ≤ e^(−α0 t), "
                   "false for this A (row claim-5.5-alpha0)" if holds else "")


@finds("eq-5.24")
def _b24(ctx):
    return _bound_finding(ctx, 0, "X1")


@finds("eq-5.26")
def _b26(ctx):
    return _bound_finding(ctx, 2, "X3")


@finds("eq-5.27")
def _b27(ctx):
    return _bound_finding(ctx, 3, "X4")


@finds("eq-5.25", "claim-5.6-quadratic-bounds")
def _b25(ctx):
    lin = _sens(ctx, "X2_linearity")
    below = lin["bound_5_25_below_X2_for_dA_below"]
    return Finding(f"X2 is linear in δA: ‖δA‖ down {lin['ratio_dA']:.3g}× (its square "
                   f"{lin['ratio_dA_squared']:.3g}×) takes X2 down {lin['ratio_X2']:.3g}×, so a "
                   f"bound in ‖δA‖² fails for ‖δA‖ < {below['printed_d']:.2g} (d = size) or "
                   f"< {below['corrected_d']:.2g} (d = κ(V)); at the tested ‖δA‖ it holds",
                   CONTRADICTED, "wrong order in δA")


@finds("eq-5.28")
def _b28(ctx):
    printed, corrected = _sens(ctx, "bounds_printed_d"), _sens(ctx, "bounds_corrected_d")
    return Finding(f"holds, at {printed['ratio_5_28']:.2g}× the value (d = {printed['d']:.0f}) and "
                   f"{corrected['ratio_5_28']:.2g}× (d = κ(V) = {corrected['d']:.0f})",
                   QUALITATIVE, "vacuous; its powers of g0, α0 differ from its own (5.24–5.27)")


@finds("eq-5.29")
def _b29(ctx):
    from itogen.runtime.core.scenario import load_scenario

    sc = load_scenario("test-a")
    g = _sens(ctx, "perturbation", "gain_scale")
    w0, z0 = sc.data["gain"]["omega0"], sc.data["gain"]["zeta0"]
    n = 2
    dK = np.hstack([(g**2 - 1) * w0**2 * np.eye(n), 2 * z0 * (g - 1) * w0 * np.eye(n)])
    dKt = np.vstack([np.zeros((n, 2 * n)), dK])                       # δK̃ = [0; δK]
    dA = np.block([[np.zeros((2 * n, 2 * n)), dKt], [np.zeros((2 * n, 2 * n)), -dKt]])
    lhs, rhs = np.linalg.norm(dA, 2) ** 2, 2 * np.linalg.norm(dK, "fro") ** 2
    return Finding(f"‖δA‖₂² = {lhs:.4g} ≤ 2‖δK‖_F² = {rhs:.4g} for the +10 % gain change",
                   _verdict(lhs <= rhs * (1 + 1e-12)))


@finds("claim-5.5-sensitivity-terms")
def _terms(ctx):
    t = _sens(ctx, "terms")
    return Finding(f"X2 + X3 + X4 = {t['X2'] + t['X3'] + t['X4']:.3g} beside X1 = {t['X1']:.3g}; "
                   "the figure shows E‖ξ‖² against the gain and θ", QUALITATIVE,
                   "the split is computed; the bounds on it are vacuous")
