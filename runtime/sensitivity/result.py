"""What ``itogen sensitivity`` computes for one scenario and law (:class:`SensitivityResult`), and
the JSON document it prints from it."""

from __future__ import annotations

from dataclasses import dataclass, fields

#: The keys of the bounds and the assumptions behind them, in the order the JSON gives them
#: when they are not defined (each None, and :attr:`SensitivityResult.not_defined` says why).
UNDEFINED_BOUNDS = ("bound_printed", "bound_terms", "bound_terms_each", "bound_holds",
                    "bounds_printed_d", "bounds_corrected_d", "phi_norm_exceeds_exp",
                    "phi_norm_check", "X2_linearity")


@dataclass(frozen=True)
class SensitivityResult:
    """The Chapter 5 numbers of one scenario and law (:func:`runtime.sensitivity.run.
    run_sensitivity`). E‖ξ‖² is in rad² + (rad/s)², averaged over t ≥ 1 s; the *perturbed
    case* has the gains ω0 × ``gain_scale`` and the robot's θ at ``theta_box_position`` of its
    ± box (the controller keeps the nominal θ). Where a quantity is not defined for the law,
    it is None and :attr:`not_defined` says why under its name.

    Attributes
    ----------
    scenario, law, model, model_folder : str
        The scenario's name, the gain law, the model's name and its generated folder.
    perturbation : dict
        ``gain_scale`` and ``theta_box_position`` of the perturbed case.
    mse_predicted : float
        E‖ξ‖² of the perturbed case from the exact linearisation [rad² + (rad/s)²].
    terms : dict
        X1…X4 of (5.23) [rad² + (rad/s)²].
    X2_method : str
        How X2's derivative was computed (the generated adjoint, or central differences).
    bound_constants : dict
        α0 [s⁻¹], d = κ(V), g0, ψ0 and the matrix size m along the trajectory.
    mse_monte_carlo : dict
        ``mean``, ``std``, ``std_of_mean`` of the simulated E‖ξ‖² and its ``trials``.
    prediction_over_monte_carlo : float
        The prediction over the Monte Carlo mean.
    grad_check_max_rel_error : float or None
        AD gradient against central differences (max relative error).
    parameters : dict or None
        θ's entries ranked by their effect over the box's half-width.
    A_printed_vs_exact_rel : float
        Relative Frobenius distance of the printed A_t (5.9) to the exact A.
    A_printed_max_real_eigenvalue, A_exact_alpha0 : float
        The printed A_t's largest real part of an eigenvalue, and −that of the exact A [s⁻¹].
    A_exact_norm_max, f_norm_median : float
        max ‖A‖ along the trajectory; the median ‖f‖ of the law's f = x_d − x̂.
    prediction_valid : bool
        The exact linearisation is stable (α0 > 0).
    not_defined : dict of str
        Why each quantity that is None (or kept only for the record) is not defined.
    bounds_printed_d, bounds_corrected_d : dict or None
        (5.24–5.28) with d = the matrix size (as printed) and d = κ(V) (corrected).
    bound_printed, bound_terms, bound_terms_each, bound_holds : optional
        The corrected reading under the names the first version had.
    delta_A_norm, delta_theta_norm : float or None
        ‖δA‖₂ and ‖δθ‖ of the perturbed case; None (and absent from the JSON) where the
        bounds are not defined.
    phi_norm_exceeds_exp : float or None
        sup ‖Φ(t,τ)‖ e^(α0(t−τ)) (the printed assumption: ≤ 1).
    phi_norm_check, X2_linearity : dict or None
        That assumption measured; X2's order in δA.
    rest_linearisation : dict
        The noise-free loop at a reference at rest, linearised.
    worst_case : dict or None
        IPOPT's worst θ in the box, confirmed by simulation.
    figure : str or None
        The figure's path, where one was asked for and drawn.
    """

    scenario: str
    law: str
    model: str
    model_folder: str
    perturbation: dict
    mse_predicted: float
    terms: dict
    X2_method: str
    bound_constants: dict
    mse_monte_carlo: dict
    prediction_over_monte_carlo: float
    grad_check_max_rel_error: float | None
    parameters: dict | None
    A_printed_vs_exact_rel: float
    A_printed_max_real_eigenvalue: float
    A_exact_alpha0: float
    A_exact_norm_max: float
    f_norm_median: float
    prediction_valid: bool
    not_defined: dict
    bounds_printed_d: dict | None
    bounds_corrected_d: dict | None
    bound_printed: float | None
    bound_terms: float | None
    bound_terms_each: list | None
    bound_holds: dict | None
    delta_A_norm: float | None     # noqa: N815 (the JSON's key: δA, as the thesis writes it)
    delta_theta_norm: float | None
    phi_norm_exceeds_exp: float | None
    phi_norm_check: dict | None
    X2_linearity: dict | None
    rest_linearisation: dict
    worst_case: dict | None
    figure: str | None = None

    def as_dict(self) -> dict:
        """The JSON document ``itogen sensitivity --json`` prints (and ``--out`` writes as
        sensitivity.json): every field in this order, except that where the bounds are not
        defined their keys come in :data:`UNDEFINED_BOUNDS`'s order without ``delta_A_norm``
        and ``delta_theta_norm``, and ``figure`` only where there is one."""
        names = [f.name for f in fields(self)]
        head = names[:names.index("bounds_printed_d")]
        if self.delta_A_norm is None:
            names = [*head, *UNDEFINED_BOUNDS, "rest_linearisation", "worst_case", "figure"]
        document = {name: getattr(self, name) for name in names}
        if self.figure is None:
            del document["figure"]
        return document
