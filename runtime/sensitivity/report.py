"""The Chapter 5 sections of ``report.md``: sensitivity, bounds and worst case, for the fixed
gains and the lyapunov law, and for a URDF arm; what they find is kept in the report's context as
the capability's :class:`SensitivityResults`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from itogen.runtime.sensitivity.analysis import LAWS
from itogen.runtime.sensitivity.checks import TRIALS
from itogen.runtime.sensitivity.result import SensitivityResult

if TYPE_CHECKING:
    from itogen.runtime.report.context import ReportContext


@dataclass
class SensitivityResults:
    """What the Chapter 5 sections found, for the inventory.

    Attributes
    ----------
    by_law : dict of str to SensitivityResult
        Test A with the checks' Monte Carlo runs, for each law of
        :data:`~runtime.sensitivity.analysis.LAWS`; empty in a quick run.
    urdf : SensitivityResult or None
        The URDF arm's (:func:`section_sensitivity_urdf`), fixed gains.
    """

    by_law: dict[str, SensitivityResult] = field(default_factory=dict)
    urdf: SensitivityResult | None = None


def section_sensitivity(report, ctx: ReportContext) -> None:
    title = "Chapter 5: sensitivity and robustness of the mean-square error"
    if ctx.quick:
        report.add(title, "Not run in a quick reproduce (it compiles ~6 MB of generated C on "
                          "first use); `itogen reproduce` or `itogen sensitivity` runs it.")
        return
    from itogen.runtime.sensitivity.run import run_sensitivity

    # The fixed law's numbers are the checks' (the same memo); only its figure is new.
    results = {law: run_sensitivity("test-a", law=law, trials=TRIALS,
                                    out=str(ctx.out / "figures"), progress=ctx.progress,
                                    memo=ctx.memo)
               for law in LAWS}
    ctx.setdefault("sensitivity", SensitivityResults()).by_law = results
    parts = [_intro(), _table(results)]
    parts += [_fixed_text(results["fixed"]), _lyapunov_text(results["lyapunov"])]
    report.add(title, "\n".join(parts))


def _intro() -> str:
    return """
Simulation, Test A, CD-EKF. The *perturbed case* has ω0 + 10 % and the robot's θ at the upper
corner of Table 4.2's box (the controller keeps the nominal θ). ξ = [x − x̂; x − x_d];
E‖ξ‖² [rad² + (rad/s)²] is averaged over t ≥ 1 s. Predicted from the exact linearisation of
one closed-loop sample by CasADi (Σ_(k+1) = Φ Σ Φᵀ + Γ Γᵀ along the noise-free perturbed
trajectory, plus the squared mean error). Two readings of d in the bounds (5.24–5.28): *as
printed*, d = the size of A_t (8 for the Phantom's ξ) under the assumption
‖Φ(t,τ)‖ ≤ e^(−α0(t−τ)); *corrected*, d = κ(V), the eigenvector condition number of the exact A
(max along the trajectory), since for a non-normal A only ‖e^(As)‖ ≤ κ(V) e^(−α0 s) holds.
"""


def _g(value, fmt=".4g"):
    if isinstance(value, str):
        return value
    return "not defined" if value is None else format(value, fmt)


def _table(results: dict[str, SensitivityResult]) -> str:
    f, ly = results["fixed"], results["lyapunov"]

    def row(label, get, fmt=".4g"):
        cells = []
        for r in (f, ly):
            try:
                cells.append(_g(get(r), fmt))
            except (TypeError, KeyError):
                cells.append("not defined")
        return f"| {label} | {cells[0]} | {cells[1]} |"

    def valid(get):
        return lambda r: get(r) if r.prediction_valid else None

    def over_monte_carlo(r):
        text = format(r.prediction_over_monte_carlo, ".3g")
        return text if r.prediction_valid else f"{text} (the linearisation is unstable)"

    def bound(name, entry):
        return lambda r: None if getattr(r, name) is None else getattr(r, name)[entry]

    fm, lm = f.mse_monte_carlo, ly.mse_monte_carlo
    rows = [
        "| quantity | fixed gains | lyapunov law |", "|---|---|---|",
        row("predicted E‖ξ‖²", valid(lambda r: r.mse_predicted), ".5g"),
        row("X1 (noise, nominal gains)", valid(lambda r: r.terms["X1"])),
        row("X2 (first order in the gain change)", valid(lambda r: r.terms["X2"])),
        row("X3 (higher order)", valid(lambda r: r.terms["X3"])),
        row("X4 (mean error: δθ and tracking bias)", valid(lambda r: r.terms["X4"])),
        f"| Monte Carlo ({fm['trials']} runs) | {fm['mean']:.5g} ± "
        f"{fm['std_of_mean']:.2g} | {lm['mean']:.5g} ± {lm['std_of_mean']:.2g} |",
        row("linearised prediction / Monte Carlo", over_monte_carlo),
        row("AD gradient vs central differences (max rel. error)",
            lambda r: r.grad_check_max_rel_error, ".2g"),
        row("α0 [s⁻¹] (−max Re eig of the exact A; < 0: unstable)",
            lambda r: r.A_exact_alpha0, ".3g"),
        row("sup ‖Φ(t,τ)‖ e^(α0(t−τ)) (printed assumption: ≤ 1)",
            lambda r: r.phi_norm_exceeds_exp, ".3g"),
        row("term-wise bound, **d = matrix size (as printed)**",
            bound("bounds_printed_d", "sum"), ".3g"),
        row("(5.28) as printed, d = matrix size", bound("bounds_printed_d", "printed_5_28"),
            ".3g"),
        row("term-wise bound, **d = κ(V) (corrected)**", bound("bounds_corrected_d", "sum"),
            ".3g"),
        row("(5.28) as printed, d = κ(V)", bound("bounds_corrected_d", "printed_5_28"), ".3g"),
        row("bound / predicted, d = matrix size", bound("bounds_printed_d", "ratio_terms"),
            ".2g"),
        row("bound / predicted, d = κ(V)", bound("bounds_corrected_d", "ratio_terms"), ".2g"),
    ]
    return "\n".join(rows) + "\n"


def _fixed_text(r: SensitivityResult) -> str:
    c, wc, x2 = r.bound_constants, r.worst_case, r.X2_linearity
    phi, p, k = r.phi_norm_check, r.bounds_printed_d, r.bounds_corrected_d
    corner = ", ".join(f"{v:+.2f}" for v in wc["box_position"])
    fails = x2["bound_5_25_below_X2_for_dA_below"]
    return f"""
**Fixed gains.** The prediction matches the Monte Carlo. Constants from the exact A along the
trajectory: α0 = {c['alpha0']:.3g} s⁻¹, κ(V) = {c['d']:.0f}, matrix size {c['m']},
g0 = {c['g0']:.3g}, ψ0 = {c['psi0']:.3g}; ‖δA‖ = {r.delta_A_norm:.4g} (5.11, 5.29),
‖δθ‖ = {r.delta_theta_norm:.3g}.

* *The assumption ‖Φ(t,τ)‖ ≤ e^(−α0(t−τ)) under (5.24) is false here*: along the trajectory
  ‖Φ(t,τ)‖ e^(α0(t−τ)) reaches {phi['worst_ratio']:.3g} (at t − τ = {phi['at_lag_s'] * 1e3:.0f}
  ms), because A is far from normal; it {'stays below' if phi['holds_with_kappa'] else
  'exceeds even'} κ(V) = {c['d']:.0f}, the factor the corrected reading uses.
  Even so the corrected reading is not a proof: Tr of the {c['m']} × {c['m']} integrand
  adds a factor up to the matrix size that (5.24) omits, and κ(V) of the frozen A does not
  bound a time-varying Φ in general (here it {'does' if phi['holds_with_kappa'] else
  'does not'}, measured).
* *Both readings bound the value, and both say little*: with d as printed the term-wise sum is
  {p['ratio_terms']:.1e}× the predicted E‖ξ‖² ((5.28) as printed {p['ratio_5_28']:.1e}×),
  with d = κ(V) {k['ratio_terms']:.1e}× ({k['ratio_5_28']:.1e}×). Each term bounds its own X
  (|X1|…|X4|): {_yes(p['each_term_holds'])} with d as printed, {_yes(k['each_term_holds'])}
  with d = κ(V). The gain term ‖δA‖² d³ g0²/α0² dominates. The printed
  (5.28) mixes powers (g0 vs g0², g0³ vs g0², α0² vs α0³) relative to its own (5.24–5.27).
* *X2 is linear in δA, the thesis bounds it by a term in ‖δA‖² (5.25).* From ω0 × 1.1 to
  ω0 × 1.01, ‖δA‖ shrinks {x2['ratio_dA']:.3g}× (its square {x2['ratio_dA_squared']:.3g}×);
  the first-order X2 shrinks {x2['ratio_X2']:.3g}× and the measured change of the noise part
  (X2 + X3) {x2['ratio_cov_change']:.3g}×, i.e. like ‖δA‖, not its square. So (5.25) falls
  below |X2| for small gain changes: for ‖δA‖ < {fails['printed_d']:.2g} (printed d) or
  < {fails['corrected_d']:.2g} (d = κ(V)). It holds at every gain change a reader would try
  only because its constant is huge.

**The printed drift matrix A_t (5.9) is not the linearised closed loop.** Its Frobenius
distance to the exact one is only {r.A_printed_vs_exact_rel:.2%} (both are dominated by the
same large entries), but its eigenvalues have real parts up to
+{r.A_printed_max_real_eigenvalue:.3g} s⁻¹ — unstable — while the exact closed loop has all
real parts ≤ −{r.A_exact_alpha0:.3g} s⁻¹. The unstable part is the block −psi_jac − K̃
acting on k: computed torque cancels the robot's dynamics, so the exact k-block is close to
[[0, I], [−Kp, −Kd]].

Worst case over the ± box (IPOPT on the steady-state E‖ξ‖² at rest; the rest linearisation
has spectral radius {r.rest_linearisation['spectral_radius']:.4f} < 1): θ at box positions
{corner} (−1 = lower bound); predicted {wc['mse_predicted']:.5g} vs nominal
{wc['mse_nominal_predicted']:.5g}; confirmed by simulation at that θ:
{wc['mse_simulated']:.5g} ± {wc['mse_simulated_std_of_mean']:.2g}.

The figure's panels both pass through the perturbed case (★), so the bound it marks there is
the table's {r.bound_terms:.3g}.

![sensitivity](figures/sensitivity_{r.scenario}_fixed.png)
"""


def _yes(flags: dict) -> str:
    failing = [name for name, ok in flags.items() if not ok]
    return "all hold" if not failing else f"fails for {', '.join(failing)}"


def _lyapunov_text(r: SensitivityResult) -> str:
    nd = r.not_defined
    return f"""
**Lyapunov law: most of Chapter 5 is not defined for it, measured.** The simulated loop is
stable (Monte Carlo E‖ξ‖² {r.mse_monte_carlo['mean']:.4g}), but

* the prediction and the bounds: {nd['bound_terms']}. Table entries marked "not defined" are
  for this reason; the linearisation's X1…X4 are kept in `itogen sensitivity`'s JSON only.
* the gradient check: {nd['grad_check_max_rel_error']}.
* the worst case at rest: {nd['worst_case']}.
"""


#: The URDF arm of the report's Chapter 5 section for a real robot (a packaged robot,
#: :mod:`runtime.robots`), and its Monte Carlo runs.
ARM = "ur5_robot"
ARM_TRIALS = 20
#: A quick run's arm and runs: the smallest packaged robot, so that its first run generates and
#: compiles in seconds rather than UR5's ≈ 3 min.
QUICK_ARM = "double_pendulum"
QUICK_TRIALS = 10


def section_sensitivity_urdf(report, ctx: ReportContext) -> None:
    """Chapter 5 for a URDF arm: prediction against Monte Carlo and the parameters that matter
    most (``itogen sensitivity --urdf``), fixed gains; a quick run takes the double pendulum
    with fewer runs and says so."""
    from itogen.runtime.robots import robot_path
    from itogen.runtime.sensitivity.run import run_sensitivity

    arm, trials = (QUICK_ARM, QUICK_TRIALS) if ctx.quick else (ARM, ARM_TRIALS)
    urdf = robot_path(arm)
    r = run_sensitivity(law="fixed", trials=trials, urdf=str(urdf), progress=ctx.progress,
                        memo=ctx.memo)
    ctx.setdefault("sensitivity", SensitivityResults()).urdf = r
    quick = _quick_note(r, arm, trials) if ctx.quick else ""
    report.add(f"Chapter 5 on a URDF arm: {arm}", quick + urdf_text(r, urdf.name))


def _quick_note(r: SensitivityResult, arm: str, trials: int) -> str:
    """What a quick run's section took instead of the full run's arm and runs."""
    from pathlib import Path

    from itogen.runtime.core.loader import read_manifest

    joints = len(read_manifest(Path(r.model_folder))["joint_names"])
    return (f"\n*Quick run*: the packaged {arm} ({joints} joints) with {trials} Monte Carlo "
            f"runs, in place of {ARM} with {ARM_TRIALS}; `itogen reproduce` runs {ARM}.\n")


def urdf_text(r: SensitivityResult, urdf: str) -> str:
    """The section's text from a ``run_sensitivity(urdf=…)`` result for the file ``urdf``."""
    mc, t, wc, ranking = r.mse_monte_carlo, r.terms, r.worst_case, r.parameters
    z = abs(r.mse_predicted - mc["mean"]) / mc["std_of_mean"]
    rows = ["| rank | parameter | dE‖ξ‖²/dθ | half-width | effect over the half-width |",
            "|---|---|---|---|---|"]
    for k, row in enumerate(ranking["top"], 1):
        unit = row["gradient_unit"].removeprefix("E‖ξ‖² per ")
        rows.append(f"| {k} | `{row['name']}` | {row['gradient']:+.3g} per {unit} | "
                    f"{row['halfwidth']:.3g} | {row['effect_over_halfwidth']:.3g} |")
    bodies = ", ".join(f"{name} {value:.2g}" for name, value in
                       list(ranking["by_body"].items())[:3])
    worst = ("not defined: " + r.not_defined["worst_case"] if wc is None else
             f"predicted {wc['mse_predicted']:.4g} against {wc['mse_nominal_predicted']:.4g} at "
             f"the nominal θ, simulated there {wc['mse_simulated']:.4g} ± "
             f"{wc['mse_simulated_std_of_mean']:.2g} ({wc['ipopt_status']})")
    checks = (f"{r.grad_check_max_rel_error:.2g}; "
              f"{ranking['grad_check_max_rel_error']:.2g}")
    return f"""
`itogen sensitivity --urdf {urdf}` ({r.model}: its default scenario, fixed gains). θ is
each link's mass, centre of mass and inertia and each joint's damping
({len(ranking['all'])} entries); the perturbed case has ω0 + 10 % and the robot's θ at the
upper corner of its ± box (the controller keeps the nominal θ). The linearisation is chained
through each block's Jacobian (the plant's rows exact; the EKF's prediction with psi_jac held
at x̂⁺, which differs from the exact Jacobian by 1e-6–1e-4 relative on the Phantom).

| quantity | value |
|---|---|
| predicted E‖ξ‖² | {r.mse_predicted:.5g} |
| X1, X2, X3, X4 | {t['X1']:.3g}, {t['X2']:.3g}, {t['X3']:.3g}, {t['X4']:.3g} |
| Monte Carlo ({mc['trials']} runs) | {mc['mean']:.5g} ± {mc['std_of_mean']:.2g} |
| prediction − Monte Carlo, in standard errors | {z:.2f} |
| AD gradient vs central differences: noise part; whole | {checks} |
| α0 of the exact A [s⁻¹] | {r.A_exact_alpha0:.3g} |
| printed A_t (5.9) vs exact, relative | {r.A_printed_vs_exact_rel:.3g} |

The five parameters whose error moves E‖ξ‖² the most over their half-width ({ranking['at']}):

{chr(10).join(rows)}

By link, the effects summed: {bodies}. Worst case over the box at rest: {worst}.
"""
