"""``itogen sensitivity``: the Chapter 5 numbers for one scenario and law, as one JSON document,
and the figure of E‖ξ‖² against gain and parameter perturbation."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from runtime import sensitivity as sens
from runtime.loader import load
from runtime.progress import Progress
from runtime.scenario import load_scenario


def run_sensitivity(scenario: str = "test-a", *, law: str = "fixed", trials: int = 20,
                    out: str | None = None, progress: bool = True,
                    campaign: dict | None = None) -> dict:
    """Predicted vs Monte Carlo E‖ξ‖² for the perturbed case, its terms, bounds, gradient
    check, the printed A_t against the exact one, and the worst case over the ± box."""
    sc = load_scenario(scenario)
    gen = load(sc.data["model"])
    sens._check_law(gen, law)
    bar = Progress(6, f"sensitivity {sc.name} {law}", enabled=progress, min_seconds=1.0)
    gain = 1 + sens.GAIN_PERTURBATION
    theta = gen.theta_nominal + sens.THETA_PERTURBATION * gen.theta_halfwidth
    terms = sens.terms(gen, sc, law, theta, gain)
    bar.step("terms")
    grad_err = (sens.gradient_check(gen, sc, law, theta)
                if f"mse_adjoint_{law}" in gen.function_names else None)
    bar.step("gradient check")
    const = sens.trajectory_constants(gen, sens.with_gain(sc, gain), law, theta)
    w0, z0 = sc.data["gain"]["omega0"], sc.data["gain"]["zeta0"]
    dK = np.hypot((gain**2 - 1) * w0**2, 2 * z0 * (gain - 1) * w0)   # ‖δK̃‖₂, K̃ = [0; Kp Kd]
    b = sens.bounds(const, dA=np.sqrt(2) * dK,
                 dtheta=float(np.linalg.norm(theta - gen.theta_nominal)))
    bar.step("bounds")
    measured = sens.measured_mse(gen, sens.with_gain(sc, gain), law, theta, trials,
                                 campaign=campaign)
    bar.step("monte carlo")
    worst = sens.worst_case(gen, sc, law)
    simulated = sens.measured_mse(gen, worst["scenario"], law, worst["theta"], trials,
                               base_seed=10_000)
    bar.step("worst case")
    result = {
        "scenario": sc.name, "law": law,
        "perturbation": {"gain_scale": gain, "theta_box_position": sens.THETA_PERTURBATION},
        "mse_predicted": terms["total"],
        "terms": {k: terms[k] for k in ("X1", "X2", "X3", "X4")},
        "bound_printed": b["printed"], "bound_terms": b["sum"],
        "bound_terms_each": b["terms"],
        "bound_holds": {"printed": bool(b["printed"] >= terms["total"]),
                        "terms": bool(b["sum"] >= terms["total"])},
        "bound_constants": {k: const[k] for k in ("alpha0", "d", "g0", "psi0")},
        "mse_monte_carlo": {"mean": float(measured.mean()), "std": float(measured.std(ddof=1)),
                            "std_of_mean": float(measured.std(ddof=1) / np.sqrt(trials)),
                            "trials": trials},
        "grad_check_max_rel_error": grad_err,
        "worst_case": None if worst is None else {"theta": worst["theta"].tolist(),
                       "box_position": worst["box_position"].tolist(),
                       "mse_predicted": worst["mse_predicted"],
                       "mse_simulated": float(simulated.mean()),
                       "mse_simulated_std_of_mean": float(simulated.std(ddof=1) / np.sqrt(trials)),
                       "mse_nominal_predicted": worst["mse_nominal"],
                       "ipopt_status": worst["status"]},
        "A_printed_vs_exact_rel": const["A_printed_vs_exact_rel"],
        "A_printed_max_real_eigenvalue": const["printed_max_real_eig"],
        "A_exact_alpha0": const["alpha0"],
    }
    if out:
        result["figure"] = str(sensitivity_figure(gen, sc, law, Path(out), b, const, trials=4))
    bar.step("done")
    return result


def sensitivity_figure(gen, sc, law, out: Path, bound, const, *, trials: int) -> Path:
    """E‖ξ‖² against ω0 scale and against θ's position in the box: predicted curve, Monte
    Carlo points (mean ± std of mean) and the term-wise bound."""
    from runtime.plots import plot_sensitivity

    scales = np.linspace(0.7, 1.3, 13)
    positions = np.linspace(-1, 1, 11)
    th0, hw = gen.theta_nominal, gen.theta_halfwidth
    gain_curve = [sens.predict(gen, sens.with_gain(sc, k), law)["mse"] for k in scales]
    theta_curve = [sens.predict(gen, sc, law, th0 + s * hw)["mse"] for s in positions]
    gain_mc = [(k, sens.measured_mse(gen, sens.with_gain(sc, k), law, th0, trials, base_seed=500))
               for k in scales[::3]]
    theta_mc = [(s, sens.measured_mse(gen, sc, law, th0 + s * hw, trials, base_seed=700))
                for s in positions[::5]]
    w0, z0 = sc.data["gain"]["omega0"], sc.data["gain"]["zeta0"]
    gain_bound = [sens.bounds(const, dA=np.sqrt(2) * np.hypot((k**2 - 1) * w0**2,
                                                           2 * z0 * (k - 1) * w0),
                           dtheta=0.0)["sum"] for k in scales]
    theta_bound = [sens.bounds(const, dA=0.0, dtheta=float(np.linalg.norm(s * hw)))["sum"]
                   for s in positions]
    out.mkdir(parents=True, exist_ok=True)
    return plot_sensitivity(scales, gain_curve, gain_mc, gain_bound, positions, theta_curve,
                            theta_mc, theta_bound, out / f"sensitivity_{sc.name}_{law}.png")
