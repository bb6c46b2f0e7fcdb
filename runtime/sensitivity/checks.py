"""Chapter 5 checks: AD gradients, prediction vs Monte Carlo, the bounds, the worst case."""

from __future__ import annotations

from itogen.runtime.core.checks import Check, claim, with_memo
from itogen.runtime.core.memo import Memo
from itogen.runtime.sensitivity.result import SensitivityResult

#: Monte Carlo runs of the checks' case (Test A, fixed gains), which the report's section shares.
TRIALS = 40


def _result(memo: Memo) -> SensitivityResult:
    """The checks' case, computed once in ``memo``."""
    from itogen.runtime.sensitivity.run import run_sensitivity

    return run_sensitivity("test-a", law="fixed", trials=TRIALS, memo=memo)


def check_gradient(memo: Memo) -> Check:
    err = _result(memo).grad_check_max_rel_error
    return claim("sensitivity_gradient_ad_vs_central_differences", "max relative error", err,
                 "≤", 1e-5, "reverse-mode AD of the predicted noise MSE w.r.t. ω0, ζ0 and the "
                 "robot's θ vs central differences of the compiled prediction")


def check_monte_carlo(memo: Memo) -> Check:
    r = _result(memo)
    mc = r.mse_monte_carlo
    z = abs(r.mse_predicted - mc["mean"]) / mc["std_of_mean"]
    return claim("sensitivity_prediction_vs_monte_carlo",
                 "|prediction − Monte Carlo| in standard errors", z, "≤", 3.0,
                 f"gains +10 %, θ at the box's upper corner: predicted E‖ξ‖² "
                 f"{r.mse_predicted:.5g} vs Monte Carlo {mc['mean']:.5g} ± "
                 f"{mc['std_of_mean']:.2g} ({mc['trials']} runs)")


def check_bounds(memo: Memo) -> Check:
    r = _result(memo)
    printed, corrected = r.bounds_printed_d, r.bounds_corrected_d
    ratio = corrected["ratio_terms"]
    return claim("sensitivity_bounds_5.24_5.28_hold", "corrected bound / MSE", ratio, "≥", 1.0,
                 f"term-wise bound and (5.28) as printed ≥ predicted {r.mse_predicted:.3g}, "
                 f"with d = matrix size {printed['d']:.0f} (as printed: {printed['sum']:.3g}, "
                 f"{printed['printed_5_28']:.3g}) and d = κ(V) = {corrected['d']:.0f} "
                 f"(corrected: {corrected['sum']:.3g}, {corrected['printed_5_28']:.3g}); they "
                 f"hold, but {ratio:.1e}× the value with d = κ(V) "
                 f"(α0 = {r.bound_constants['alpha0']:.3g})",
                 also={"the printed bounds hold": printed["holds_terms"] and printed["holds_5_28"],
                       "the corrected ones hold": (corrected["holds_terms"]
                                                   and corrected["holds_5_28"])})


def check_worst_case(memo: Memo) -> Check:
    wc = _result(memo).worst_case
    z = abs(wc["mse_predicted"] - wc["mse_simulated"]) / wc["mse_simulated_std_of_mean"]
    worse = wc["mse_predicted"] > wc["mse_nominal_predicted"]
    return claim("sensitivity_worst_case_confirmed",
                 "|predicted − simulated| in standard errors", z, "≤", 3.0,
                 f"IPOPT worst θ (box position {[round(p, 2) for p in wc['box_position']]}): "
                 f"predicted steady-state E‖ξ‖² {wc['mse_predicted']:.5g} (nominal "
                 f"{wc['mse_nominal_predicted']:.5g}), simulated {wc['mse_simulated']:.5g} ± "
                 f"{wc['mse_simulated_std_of_mean']:.2g}",
                 also={"worse than the nominal θ": worse})


def sensitivity_checks(*, quick: bool = False, memo: Memo | None = None):
    """The Chapter 5 checks, one computation shared through ``memo`` (the run's; without one,
    a memo of these checks'); none in a quick run (they compile ~6 MB of C on first use)."""
    memo = Memo() if memo is None else memo
    checks = (check_gradient, check_monte_carlo, check_bounds, check_worst_case)
    return [] if quick else [with_memo(check, memo) for check in checks]
