"""Chapter 5 checks: AD gradients, prediction vs Monte Carlo, the bounds, the worst case."""

from __future__ import annotations

from functools import lru_cache

from runtime.checks import Check

TRIALS = 40


@lru_cache(maxsize=1)
def _result() -> dict:
    from runtime.sensitivity_run import run_sensitivity

    return run_sensitivity("test-a", law="fixed", trials=TRIALS, progress=False)


def check_gradient() -> Check:
    err = _result()["grad_check_max_rel_error"]
    return Check("sensitivity_gradient_ad_vs_central_differences", err <= 1e-5, err, 1e-5,
                 "reverse-mode AD of the predicted noise MSE w.r.t. ω0, ζ0 and the robot's θ "
                 "vs central differences of the compiled prediction, max relative error")


def check_monte_carlo() -> Check:
    r = _result()
    mc = r["mse_monte_carlo"]
    z = abs(r["mse_predicted"] - mc["mean"]) / mc["std_of_mean"]
    return Check("sensitivity_prediction_vs_monte_carlo", z <= 3.0, z, 3.0,
                 f"gains +10 %, θ at the box's upper corner: predicted E‖ξ‖² "
                 f"{r['mse_predicted']:.5g} vs Monte Carlo {mc['mean']:.5g} ± "
                 f"{mc['std_of_mean']:.2g} ({mc['trials']} runs); value = |difference| in "
                 "standard errors of the Monte Carlo mean")


def check_bounds() -> Check:
    r = _result()
    ratio = r["bound_terms"] / r["mse_predicted"]
    holds = r["bound_holds"]["terms"] and r["bound_holds"]["printed"]
    return Check("sensitivity_bounds_5.24_5.28_hold", holds, ratio, 1.0,
                 f"term-wise bound {r['bound_terms']:.3g} and printed (5.28) "
                 f"{r['bound_printed']:.3g} ≥ predicted {r['mse_predicted']:.3g}: they hold, "
                 f"but {ratio:.1e}× the value (d = {r['bound_constants']['d']:.0f}, "
                 f"α0 = {r['bound_constants']['alpha0']:.3g}); value = bound / MSE")


def check_worst_case() -> Check:
    wc = _result()["worst_case"]
    z = abs(wc["mse_predicted"] - wc["mse_simulated"]) / wc["mse_simulated_std_of_mean"]
    worse = wc["mse_predicted"] > wc["mse_nominal_predicted"]
    return Check("sensitivity_worst_case_confirmed", z <= 3.0 and worse, z, 3.0,
                 f"IPOPT worst θ (box position {[round(p, 2) for p in wc['box_position']]}): "
                 f"predicted steady-state E‖ξ‖² {wc['mse_predicted']:.5g} (nominal "
                 f"{wc['mse_nominal_predicted']:.5g}), simulated {wc['mse_simulated']:.5g} ± "
                 f"{wc['mse_simulated_std_of_mean']:.2g}; value in standard errors")


def sensitivity_checks(*, quick: bool = False):
    return [] if quick else [check_gradient, check_monte_carlo, check_bounds, check_worst_case]
