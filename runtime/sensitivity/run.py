"""``itogen sensitivity``: the Chapter 5 numbers for one scenario and law, as one JSON document,
and the figure of E‖ξ‖² against gain and parameter perturbation."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from itogen.runtime.control.simulate import loop_groups
from itogen.runtime.core.loader import load, read_manifest
from itogen.runtime.core.memo import Memo
from itogen.runtime.core.progress import Progress
from itogen.runtime.core.scenario import load_scenario, scenario_and_model
from itogen.runtime.sensitivity import analysis as sens
from itogen.runtime.sensitivity import bounds as sb
from itogen.runtime.sensitivity import parameters, worst_case
from itogen.runtime.sensitivity.result import UNDEFINED_BOUNDS, SensitivityResult

D_MEANING = {"printed_d": "matrix size of A_t (as printed under 5.24)",
             "corrected_d": "eigenvector condition number κ(V) of the exact A, max along the "
                            "trajectory (substituted: ‖e^{As}‖ ≤ κ(V) e^{−α0 s})"}


def run_sensitivity(scenario: str | None = None, *, law: str = "fixed", trials: int = 20,
                    out: str | None = None, progress: bool = True,
                    campaign: dict | None = None, urdf: str | None = None,
                    urdf_options: dict | None = None,
                    memo: Memo | None = None) -> SensitivityResult:
    """Predicted vs Monte Carlo E‖ξ‖² for the perturbed case, its terms, the bounds with d as
    printed and corrected, the assumption ‖Φ(t,τ)‖ ≤ e^{−α0(t−τ)} measured, X2's order in δA,
    gradient check, the printed A_t against the exact one, and the worst case over the ± box.
    Where a quantity is not defined for the law, it is None and ``not_defined`` says why.
    ``out``: a folder for the figure. ``urdf``: that robot's model (``urdf_options``: ``lock``,
    ``fix_inertia``), its default scenario unless ``scenario`` names one; its Chapter 5
    functions are generated on first use. ``memo``: the run's
    :class:`~runtime.core.memo.Memo`, which keeps the predictions and, on the default campaign,
    the numbers: a second call with the same scenario, law, trials and robot takes them (the
    report's section takes those its checks computed; only its figure is new). Without one,
    this call's own."""
    memo = Memo() if memo is None else memo
    options = urdf_options or {}

    def compute():
        return _compute(scenario, law, trials, progress, campaign, urdf, options, memo)

    key = ("run_sensitivity", scenario, law, trials, urdf, repr(sorted(options.items())))
    result, gen, sc, const = compute() if campaign else memo.get(key, compute)
    not_defined, figure = dict(result.not_defined), None
    if out and result.bound_terms is not None:
        figure = str(sensitivity_figure(gen, sc, law, Path(out), const, trials=4, memo=memo))
    elif out:
        not_defined["figure"] = ("no figure: the bounds and the linearised prediction are not "
                                 "defined for this law (above)")
    return dataclasses.replace(result, not_defined=not_defined, figure=figure)


def _model(scenario, law, urdf, urdf_options):
    """The scenario and the loaded model: the Phantom's (or the scenario's), or a URDF's
    folder with its Chapter 5 group, whose loop and sensitivity groups compile at once."""
    if urdf is None:
        sc = load_scenario(scenario or "test-a")
        return sc, load(sc.data["model"])

    def groups(manifest):     # the adjoint's (most of the C) compiles while predictions run
        info = manifest["functions"]
        return tuple(dict.fromkeys(
            [*loop_groups(manifest, law, None)] + [info[f"{kind}_{law}"]["group"] for kind in
                                                   ("mse_horizon", "mse_adjoint")
                                                   if f"{kind}_{law}" in info]))

    sc, folder = scenario_and_model(scenario, urdf, **urdf_options, groups=groups,
                                    sensitivity=True)
    manifest = read_manifest(Path(folder))
    adjoint = manifest["functions"].get(f"mse_adjoint_{law}", {}).get("group")
    return sc, load(folder, groups=[g for g in groups(manifest) if g != adjoint])


def _compute(scenario, law, trials, progress, campaign, urdf, urdf_options, memo):
    """The numbers of :func:`run_sensitivity` and what its figure needs."""
    sc, gen = _model(scenario, law, urdf, urdf_options)
    sens._check_law(gen, law)
    bar = Progress(6, f"sensitivity {sc.name} {law}", enabled=progress, min_seconds=1.0)
    gain = 1 + sens.GAIN_PERTURBATION
    theta = gen.theta_nominal + sens.THETA_PERTURBATION * gen.theta_halfwidth
    # What needs no gradient first: the adjoint's group may still be compiling. The
    # prediction first of all: it refuses a case whose linearisation overflows.
    sens.predict(gen, sc, law, theta, memo=memo)
    const = sb.trajectory_constants(gen, sens.with_gain(sc, gain), law, theta)
    phi_xi = const.pop("phi_xi")
    measured = sens.measured_mse(gen, sens.with_gain(sc, gain), law, theta, trials,
                                 campaign=campaign)
    bar.step("monte carlo")
    has_adjoint = f"mse_adjoint_{law}" in gen.function_names
    if has_adjoint:   # the checks' differences (kept) before anything waits for the adjoint
        sens.gradient_differences(gen, sc, law, theta, memo=memo)
        parameters.whole_gradient_differences(gen, sc, law, theta, memo=memo)
    terms = sens.terms(gen, sc, law, theta, gain, memo=memo)
    grad_err = sens.gradient_check(gen, sc, law, theta, memo=memo) if has_adjoint else None
    ranking = (parameters.parameter_ranking(gen, sc, law, theta, memo=memo) if has_adjoint
               else None)
    bar.step("terms, gradient check")
    result = {
        "scenario": sc.name, "law": law, "model": gen.name, "model_folder": str(gen.folder),
        "perturbation": {"gain_scale": gain, "theta_box_position": sens.THETA_PERTURBATION},
        "mse_predicted": terms["total"],
        "terms": {k: terms[k] for k in ("X1", "X2", "X3", "X4")},
        "X2_method": terms["X2_method"],
        "bound_constants": {k: const[k] for k in ("alpha0", "d", "g0", "psi0", "m")},
        "mse_monte_carlo": {"mean": float(measured.mean()), "std": float(measured.std(ddof=1)),
                            "std_of_mean": float(measured.std(ddof=1) / np.sqrt(trials)),
                            "trials": trials},
        "prediction_over_monte_carlo": terms["total"] / float(measured.mean()),
        "grad_check_max_rel_error": grad_err,
        "parameters": ranking,
        "A_printed_vs_exact_rel": const["A_printed_vs_exact_rel"],
        "A_printed_max_real_eigenvalue": const["printed_max_real_eig"],
        "A_exact_alpha0": const["alpha0"],
        "A_exact_norm_max": const["A_exact_norm_max"],
        "f_norm_median": const["f_norm_median"],
        "prediction_valid": bool(const["alpha0"] > 0),
        "not_defined": {},
    }
    if not has_adjoint:
        result["not_defined"]["grad_check_max_rel_error"] = (
            f"no generated adjoint for law {law!r} (symbolic/codegen/writer.py generates it for "
            "'fixed' only); X2 is by central differences of the compiled prediction")
        result["not_defined"]["parameters"] = result["not_defined"]["grad_check_max_rel_error"]
    _bounds_and_assumptions(result, gen, sc, law, theta, gain, const, phi_xi, terms, memo)
    bar.step("bounds")
    _worst_case(result, gen, sc, law, trials)
    bar.step("worst case")
    bar.close()
    return SensitivityResult(**result), gen, sc, const


def _bounds_and_assumptions(result, gen, sc, law, theta, gain, const, phi_xi, terms, memo):
    """(5.24–5.28) with both readings of d, the Φ-norm assumption, X2's order in δA."""
    keys = UNDEFINED_BOUNDS
    if const["alpha0"] <= 0:
        reason = (f"the exact linearisation along the noise-free perturbed trajectory is "
                  f"unstable: its largest eigenvalue real part is {-const['alpha0']:+.3g} s⁻¹ "
                  "(the bounds need −α0 < 0; the law's K̃ depends on f = x_d − x̂ only "
                  "through its direction, so its derivative scales as 1/‖f‖; median ‖f‖ here "
                  f"{const['f_norm_median']:.2g}); "
                  f"the linearised prediction {terms['total']:.3g} is "
                  f"{result['prediction_over_monte_carlo']:.2g} × the Monte Carlo value")
        result.update(dict.fromkeys(keys + ("delta_A_norm", "delta_theta_norm")))
        for k in keys + ("mse_predicted", "terms"):
            result["not_defined"][k] = reason
        return
    dA = sb.gain_delta_A(sc, gain)
    dtheta = float(np.linalg.norm(theta_offset(gen, sens.THETA_PERTURBATION)))
    both = sb.case_bounds(const, dA=dA, dtheta=dtheta)
    mse = terms["total"]
    for key, b in both.items():
        result[f"bounds_{key}"] = {
            "d": b["d"], "d_meaning": D_MEANING[key], "terms_5_24_to_5_27": b["terms"],
            "sum": b["sum"], "printed_5_28": b["printed"],
            "holds_terms": bool(b["sum"] >= mse), "holds_5_28": bool(b["printed"] >= mse),
            "ratio_terms": b["sum"] / mse, "ratio_5_28": b["printed"] / mse,
            "each_term_holds": _each_term_holds(b["terms"], terms)}
    c = both["corrected_d"]   # the keys the first version had: d = κ(V)
    result.update({"bound_printed": c["printed"], "bound_terms": c["sum"],
                   "bound_terms_each": c["terms"],
                   "bound_holds": {"printed": bool(c["printed"] >= mse),
                                   "terms": bool(c["sum"] >= mse)},
                   "delta_A_norm": dA, "delta_theta_norm": dtheta})
    phi = sb.phi_norm_ratio(phi_xi, const["dt"], const["alpha0"])
    result["phi_norm_exceeds_exp"] = phi["worst_ratio"]
    result["phi_norm_check"] = {**phi, "holds_printed": bool(phi["worst_ratio"] <= 1.0),
                                "holds_with_kappa": bool(phi["worst_ratio"] <= const["d"])}
    slope, _ = sens.cov_slope_omega0(gen, sc, law, theta, memo=memo)
    result["X2_linearity"] = sb.x2_linearity(gen, sc, law, theta, slope, const, memo=memo)


def _each_term_holds(bound_terms, terms):
    return {name: bool(b >= abs(terms[name])) for name, b in zip(("X1", "X2", "X3", "X4"),
                                                                 bound_terms, strict=True)}


def _worst_case(result, gen, sc, law, trials):
    """IPOPT's worst θ where the loop has a stable rest equilibrium; else why not."""
    rest = sens.rest_linearisation(gen, sc, law)
    result["rest_linearisation"] = rest
    generated = f"steady_state_{law}" in gen.function_names
    runtime = not generated and law == "fixed" and f"mse_step_{law}" in gen.function_names
    if not (generated or runtime) or rest["spectral_radius"] >= 1.0:
        result["worst_case"] = None
        result["not_defined"]["worst_case"] = (
            f"no steady state at rest: after {rest['seconds']:g} s of the noise-free loop at "
            f"a reference at rest, the applied gain has norm {rest['gain_norm']:.3g} (f = 0, "
            "so the law's guard keeps its initial K = 0) and the one-sample linearisation has "
            f"spectral radius {rest['spectral_radius']:.6f} (≥ 1: the error is an undamped "
            "double integrator, Σ = ΦΣΦᵀ + ΓΓᵀ has no solution); no steady_state function "
            "is generated for this law")
        return
    worst = (worst_case.worst_case(gen, sc, law) if generated
             else worst_case.worst_case_runtime(gen, sc, law))
    simulated = sens.measured_mse(gen, worst["scenario"], law, worst["theta"], trials,
                                  base_seed=10_000)
    result["worst_case"] = {
        "theta": worst["theta"].tolist(), "box_position": worst["box_position"].tolist(),
        "mse_predicted": worst["mse_predicted"], "mse_simulated": float(simulated.mean()),
        "mse_simulated_std_of_mean": float(simulated.std(ddof=1) / np.sqrt(trials)),
        "mse_nominal_predicted": worst["mse_nominal"], "ipopt_status": worst["status"]}


def figure_data(gen, sc, law, const, *, trials: int, scales=None, positions=None,
                memo: Memo | None = None) -> dict:
    """The figure's numbers: E‖ξ‖² and both bounds against the gain scale (θ at the perturbed
    box position) and against θ's box position (gains at the perturbed scale), so both panels
    pass through the perturbed case, whose bounds are the table's (same δA, δθ, constants).
    ``memo``: the predictions' (:func:`runtime.sensitivity.analysis.predict`)."""
    gain, pos = 1 + sens.GAIN_PERTURBATION, sens.THETA_PERTURBATION
    scales = np.linspace(0.7, 1.3, 13) if scales is None else np.asarray(scales)
    positions = np.linspace(-1, 1, 11) if positions is None else np.asarray(positions)
    th0 = gen.theta_nominal

    def panel(x, cases, title):
        bounds = [sb.case_bounds(const, dA=sb.gain_delta_A(sc, k),
                                 dtheta=float(np.linalg.norm(theta_offset(gen, s))))
                  for k, s in cases]
        every = max(len(cases) // 4, 1)
        mc = [(xm, sens.measured_mse(gen, sens.with_gain(sc, k), law, th0 + theta_offset(gen, s),
                                     trials, base_seed=500))
              for xm, (k, s) in zip(x[::every], cases[::every], strict=True)]
        return {"title": title, "x": x, "mc": mc,
                "predicted": [sens.predict(gen, sens.with_gain(sc, k), law,
                                           th0 + theta_offset(gen, s), memo=memo)["mse"]
                              for k, s in cases],
                "bounds": {d: {w: [b[d][w] for b in bounds] for w in ("sum", "printed")}
                           for d in ("printed_d", "corrected_d")}}

    g = panel(scales, [(k, pos) for k in scales],
              f"gains varied; robot θ at box position s = {pos:g} (controller keeps θ₀)")
    t = panel(positions, [(gain, s) for s in positions], f"robot θ varied; ω0 × {gain:g}")
    point = sb.case_bounds(const, dA=sb.gain_delta_A(sc, gain),
                           dtheta=float(np.linalg.norm(theta_offset(gen, pos))))
    return {"gain": g, "theta": t, "label": f"{sc.name}, law {law}",
            "perturbed": {"gain": gain, "position": pos, "bounds": point,
                          "mse": sens.predict(gen, sens.with_gain(sc, gain), law,
                                              th0 + theta_offset(gen, pos), memo=memo)["mse"]}}


def theta_offset(gen, position: float) -> np.ndarray:
    """θ − θ₀ at a position in the ± box (1 = upper corner)."""
    return position * gen.theta_halfwidth


def sensitivity_figure(gen, sc, law, out: Path, const, *, trials: int,
                       memo: Memo | None = None) -> Path:
    """The PNG of :func:`figure_data` (see :func:`runtime.sensitivity.plots.plot_sensitivity`)."""
    from itogen.runtime.sensitivity.plots import plot_sensitivity

    out.mkdir(parents=True, exist_ok=True)
    data = figure_data(gen, sc, law, const, trials=trials, memo=memo)
    return plot_sensitivity(data, out / f"sensitivity_{sc.name}_{law}.png")


def format_sensitivity(result: SensitivityResult) -> str:
    """The terminal text of ``itogen sensitivity``; what is not defined for the law says why."""
    def num(value, fmt=".4g"):
        return "not defined" if value is None else format(value, fmt)

    mc, wc, r = result.mse_monte_carlo, result.worst_case, result
    undefined = r.not_defined
    predicted = None if "mse_predicted" in undefined else r.mse_predicted
    lines = [f"{r.scenario} / {r.law}: E‖ξ‖² predicted {num(predicted)}, "
             f"Monte Carlo {mc['mean']:.4g} ± {mc['std_of_mean']:.2g} ({mc['trials']} runs)"]
    if r.terms and "terms" not in undefined:
        lines.append("  terms X1..X4: " + ", ".join(f"{v:.3g}" for v in r.terms.values()))
    for label, b in (("d = matrix size (as printed)", r.bounds_printed_d),
                     ("d = κ(V) (corrected)", r.bounds_corrected_d)):
        if b:
            lines.append(f"  bounds, {label}: term-wise {b['sum']:.3g}, (5.28) "
                         f"{b['printed_5_28']:.3g}; hold: {b['holds_terms']}, {b['holds_5_28']}")
    lines.append(f"  gradient check (AD vs central differences): "
                 f"{num(r.grad_check_max_rel_error, '.2g')}")
    lines.append(f"  printed A_t vs exact: {r.A_printed_vs_exact_rel:.3g} relative; printed "
                 f"max Re λ {r.A_printed_max_real_eigenvalue:.3g}")
    if r.parameters:
        lines.append("  parameters by |dE‖ξ‖²/dθ| × half-width (gradient check "
                     f"{r.parameters['grad_check_max_rel_error']:.2g}):")
        for row in r.parameters["top"]:
            lines.append(f"    {row['name']:<24} {row['effect_over_halfwidth']:.3g}  (gradient "
                         f"{row['gradient']:+.3g} {row['gradient_unit']})")
    if wc:
        lines.append(f"  worst case at rest: predicted {wc['mse_predicted']:.4g}, simulated "
                     f"{wc['mse_simulated']:.4g} (nominal {wc['mse_nominal_predicted']:.4g})")
    by_reason: dict[str, list[str]] = {}
    for key, reason in r.not_defined.items():
        by_reason.setdefault(reason, []).append(key)
    for reason, keys in by_reason.items():
        lines.append(f"  not defined ({', '.join(keys)}): {reason}")
    return "\n".join(lines)
