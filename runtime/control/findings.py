"""Inventory finders of the thesis's chapters 3 and 4: the model, the observer, the gain law, Table
4.4 and its figures (data: the control capability's
:class:`~runtime.control.report.ControlResults`, the model's
:class:`~runtime.model.report.ModelResults`, the checks).
"""

from __future__ import annotations

import numpy as np

from itogen.runtime.report.finders import (
    CONTRADICTED,
    FINDERS,
    NOT_APPLICABLE,
    QUALITATIVE,
    REPRODUCED,
    Finding,
    MissingDataError,
    _check,
    _get,
    _verdict,
    finds,
    not_applicable,
)


def _row(ctx, scenario, label):
    return _get(ctx, "control", "results", (scenario, label))


def _rms(ctx, scenario, label, key="rms_position"):
    """Mean over seeds of a per-joint RMS [rad] (None entries: diverged)."""
    return _row(ctx, scenario, label)[key]["mean"]


def _mrad(values) -> str:
    return " / ".join("diverged" if v is None else f"{1e3 * v:.2f}" for v in values)


STABLE = ("fixed (cd-ekf)", "lyapunov (cd-ekf)", "lyapunov (kalman-bucy)", "workbook (cd-ekf)")
TESTS = ("test-a", "test-b")


def _stable_rows(ctx):
    return [(sc, lbl) for sc in TESTS for lbl in STABLE if not _row(ctx, sc, lbl)["diverged"]]


# -- not applicable ---------------------------------------------------------------------------

not_applicable("a block diagram or flowchart, no result", "fig-3.1", "fig-3.2", "fig-3.3",
               "fig-3.4", "fig-3.5", "fig-3.6", "fig-5.1", "fig-5.2", "fig-6.1", "fig-6.2",
               "fig-6.3", "fig-6.4", "fig-6.5")
not_applicable("a photograph or Simulink block of the hardware set-up", "fig-4.1", "fig-4.2",
               "fig-4.3", "fig-4.4", "fig-4.5")
not_applicable("the model is given by its energies (4.2–4.8); no experiment uses the D-H "
               "kinematics", "table-4.1")
not_applicable("no experiment of chapters 4–6 uses the task-space Jacobian; itogen works in "
               "joint space", "eq-4.9")
not_applicable("hardware set-up: the model locks q2 = 0 (thesis §4.2), the experiment holds "
               "joint 2 at 1.2 rad, which the 2-joint model cannot represent",
               "claim-4.2-joint2-locked")
not_applicable("no sample rate is printed; the simulation samples at Δ = 1 ms (the scenarios' dt)",
               "claim-4.3-sampling")
not_applicable("the simulated plant has no joint-position limits (hardware end stops)",
               "claim-4.7-joint3-saturation")
not_applicable("the thesis states the design problem but does not carry it out; itogen "
               "takes the gains as given", "claim-6.4.1-design")
not_applicable("itogen implements (3.32), M(q̂) and N(q̂, q̂̇) on the estimate; "
               "(4.21)'s M(q), N(q_d, q̇_d) is a different law the thesis does not run",
               "eq-4.21")


@finds("table-4.2", "claim-4.4-workbook-gains", "claim-4.7-tests", "eq-6.36")
def _inputs(ctx):
    return Finding("used as printed (the model's θ, the scenarios' [workbook] gains, r_var, "
                   "[gains])", NOT_APPLICABLE, "an input of the experiments, not a result")


# -- chapter 3 and the model ------------------------------------------------------------------


@finds("eq-3.1", "eq-4.1")
def _model_checks(ctx):
    names = ("casadi_equals_sympy[phantom_omni]", "psi_jac_equals_central_differences"
             "[phantom_omni]")
    checks = [_check(ctx, n) for n in names]
    worst = max(c.value for c in checks)
    return Finding(f"CasADi M, N = an independent sympy derivation and psi_jac = central "
                   f"differences (max relative error {worst:.1g})",
                   _verdict(all(c.passed for c in checks)))


@finds("claim-3.2-m-spd")
def _m_spd(ctx):
    m = _get(ctx, "model")
    if m.m11_negative is None:
        return Finding("m11 > 0 on the whole circle", REPRODUCED)
    lo, hi = m.m11_negative
    return Finding(f"with Table 4.2's nominal θ, m11(q3) ≤ 0 for q3 ∈ [{lo:.2f}, {hi:.2f}] rad "
                   f"(min {m.m11_min:.2g} kg·m²): M is not positive definite there",
                   CONTRADICTED, "holds on q3 ∈ [−π/2, π/2], where itogen checks it")


@finds("eq-3.6", "claim-3.3-position-only", "claim-4.5-rk4")
def _ekf(ctx):
    parts, ok = [], True
    for sc in TESTS:
        obs = _rms(ctx, sc, "fixed (cd-ekf)", "rms_observer_position")
        sigma_v = np.sqrt(_get(ctx, "control", "r_var", sc))
        ok &= all(v is not None and v < sigma_v for v in obs)
        parts.append(f"{sc}: RMS(q̂ − q) {_mrad(obs)} mrad vs encoder noise σ_v = "
                     f"{1e3 * sigma_v:.3g} mrad")
    from itogen.symbolic.stochastic.observers.cd_ekf import EKF_SCHEME_DESCRIPTIONS

    default, rk4 = (EKF_SCHEME_DESCRIPTIONS[k] for k in ("rosenbrock", "rk4"))
    return Finding(f"CD-EKF from positions only, Joseph update; its prediction is {default} "
                   f"(itogen's default, where the thesis integrates by RK4; {rk4} is generated "
                   "beside it as ekf_propagate_rk4 for comparison); " + "; ".join(parts),
                   _verdict(ok))


not_applicable("a derivation step (the observer-error linearisation); what it feeds, the "
               "printed drift matrix (5.9), is row eq-5.9", "eq-3.15")


@finds("eq-3.30", "eq-3.29")
def _gain_nlp(ctx):
    c = _check(ctx, "gain_nlp_equals_closed_form[thesis]")
    return Finding(f"IPOPT on (3.26) = the closed form to {c.value:.1g}", _verdict(c.passed))


@finds("claim-3.4-gain-order-one")
def _gain_order(ctx):
    norm = _get(ctx, "control", "run_stats", ("test-a", "lyapunov"), "gain_norm_late")
    return Finding(f"‖K̃‖_F = √E whatever f (the O(‖f‖) factors do cancel); its size is set by "
                   f"E: median ‖[Kp Kd]‖_F = {norm:.3g} in the Test A lyapunov run",
                   QUALITATIVE, "'order unity' holds only for E ≈ 1")


@finds("claim-3.4-gain-converges", "claim-5.4-gain-constant")
def _gain_converges(ctx):
    cv = _get(ctx, "control", "run_stats", ("test-a", "lyapunov"), "gain_cv_late")
    chatter = _row(ctx, "test-a", "lyapunov (cd-ekf)")["chatter_gain"]["mean"]
    return Finding(f"the Lyapunov-weighted gain does not settle: over t ≥ 5 s std/|mean| of the "
                   f"Kp entries = {', '.join(f'{v:.2g}' for v in cv)}; it changes by "
                   f"{chatter:.3g} (‖Δ[Kp Kd]‖_F) per sample; the printed law diverges",
                   _verdict(max(cv) < 0.1), "rank-one K̃ follows the noisy direction of f")


@finds("claim-3.4-law-tracks", "claim-4.7-good-tracking")
def _law_tracks(ctx):
    sweep = _get(ctx, "control", "sweep")
    diverged = sum(d for _, d, _ in sweep)
    runs = sum(n for _, _, n in sweep)
    rows = [_row(ctx, sc, "thesis (cd-ekf)") for sc in TESTS]
    return Finding(f"the printed law (3.30) diverges: {diverged}/{runs} runs over E = "
                   f"{sweep[0][0]:.0e}…{sweep[-1][0]:.0e}, and "
                   f"{sum(r['diverged'] for r in rows)}/{sum(r['seeds'] for r in rows)} seeds of "
                   "Tests A and B; itogen's lyapunov variant tracks",
                   CONTRADICTED if diverged else REPRODUCED)


@finds("eq-3.32")
def _ctc(ctx):
    rms = _rms(ctx, "test-a", "fixed (cd-ekf)")
    return Finding(f"implemented as printed; with constant gains it tracks Test A to "
                   f"{_mrad(rms)} mrad RMS", _verdict(all(v is not None for v in rms)))


@finds("claim-3.5-any-observer")
def _any_observer(ctx):
    a = _rms(ctx, "test-a", "lyapunov (cd-ekf)")
    b = _rms(ctx, "test-a", "lyapunov (kalman-bucy)")
    ok = all(v is not None for v in a + b)
    return Finding(f"lyapunov law with the CD-EKF {_mrad(a)} and the Kalman–Bucy observer "
                   f"{_mrad(b)} mrad (Test A)", REPRODUCED if ok else CONTRADICTED,
                   "two observers tried")


# -- chapter 4 --------------------------------------------------------------------------------


@finds("eq-4.4")
def _m11(ctx):
    c = _check(ctx, "phantom_printed_m11_inconsistent")
    return Finding(f"the printed m11 does not give the printed N1, N3 (gap {c.value:.2g} "
                   "relative); α4, α5 swapped in C3, S3 does", CONTRADICTED if c.passed
                   else REPRODUCED)


@finds("eq-4.6")
def _n(ctx):
    c = _check(ctx, "phantom_N_equals_thesis_4.6_4.7")
    return Finding(f"= the Euler–Lagrange N of the corrected m11 to {c.value:.1g}",
                   _verdict(c.passed), "with m11's α4, α5 terms swapped (row eq-4.4)")


@finds("table-4.3")
def _table_4_3(ctx):
    t = _get(ctx, "control", "table_4_3")
    return Finding(f"model M / workbook M = {t['ratio']['joint 1']:.2f} (joint 1, q3 = π, q2 = 0)"
                   f" and {t['ratio']['joint 3']:.2f} (joint 3); N is a friction coefficient "
                   "the model does not have", CONTRADICTED,
                   "Table 4.3 and Table 4.2 do not describe the same model")


def _velocity(ctx, test, signal, key="rms_steady"):
    return np.array(_get(ctx, "control", "velocity", test, signal, key))


@finds("claim-4.4-lowpass", "claim-4.8-no-velocity-sensor")
def _lowpass(ctx):
    ratios = {sc: _velocity(ctx, sc, "encoder_lowpass") / _velocity(ctx, sc, "ekf")
              for sc in TESTS}
    a, b = (_rms(ctx, "test-a", lbl) for lbl in ("fixed (cd-ekf)", "workbook (cd-ekf)"))
    ok = all(np.all(r > 1) for r in ratios.values())
    return Finding("steady velocity error, low-pass / EKF = " + "; ".join(
        f"{sc} {' / '.join(f'{v:.2g}' for v in r)}" for sc, r in ratios.items())
        + f"; position RMS fixed+EKF {_mrad(a)} vs workbook+low-pass {_mrad(b)} mrad",
        _verdict(ok))


@finds("claim-4.7-velocity-ripples")
def _ripples(ctx):
    parts, ok = [], True
    for sc in TESTS:
        ratio = _velocity(ctx, sc, "estimate_difference") / _velocity(ctx, sc, "ekf")
        spikes = _velocity(ctx, sc, "estimate_difference", "spike_factor")
        ok &= bool(np.all(ratio > 1))
        parts.append(f"{sc}: differenced q̂ / EKF velocity RMS = "
                     f"{' / '.join(f'{v:.2g}' for v in ratio)}, peak/RMS "
                     f"{' / '.join(f'{v:.2g}' for v in spikes)}")
    gauss = _get(ctx, "control", "velocity", "gaussian_peak")
    return Finding("; ".join(parts) + f" (Gaussian: {gauss:.2f}) — noisier, not spikier",
                   _verdict(ok), "differencing raises the noise everywhere, not in spikes")


@finds("claim-4.4-energy-limits-gains", "claim-4.8-saturation")
def _saturation(ctx):
    thesis = [_row(ctx, sc, "thesis (cd-ekf)") for sc in TESTS]
    lyap = [_row(ctx, sc, "lyapunov (cd-ekf)") for sc in TESTS]
    samples = sum(r["seeds"] for r in thesis) * 10_000
    sat = sum(r["saturated_samples"] for r in thesis)
    return Finding(f"the printed law saturates in {sat} of {samples} samples (Tests A, B) at "
                   f"the constrained energy; the lyapunov variant in "
                   f"{sum(r['saturated_samples'] for r in lyap)}",
                   CONTRADICTED if sat else REPRODUCED, "about the printed law (3.30)")


@finds("claim-4.4-velocity-limit")
def _velocity_limit(ctx):
    vmax = max(_get(ctx, "control", "run_stats", (sc, "fixed"), "max_abs_velocity")
               for sc in TESTS)
    return Finding(f"max |q̇| = {vmax:.2f} rad/s in the fixed-law runs", _verdict(vmax < 20))


@finds("eq-4.14")
def _kalman_bucy(ctx):
    rows = [_row(ctx, sc, "lyapunov (kalman-bucy)") for sc in TESTS]
    return Finding("stable with 10 split substeps per sample (RK4 substeps diverged from "
                   "p_position = 2e-6): "
                   + "; ".join(f"{sc} {_mrad(r['rms_position']['mean'])} mrad"
                               for sc, r in zip(TESTS, rows)),
                   _verdict(not any(r["diverged"] for r in rows)))


_FIGURES = {"fig-4.6": ("test-a", "tracking", "joint 1 position"),
            "fig-4.7": ("test-b", "tracking", "joint 1 position"),
            "fig-4.8": ("test-a", "tracking", "joint 3 position"),
            "fig-4.9": ("test-b", "tracking", "joint 3 position"),
            "fig-4.10": ("test-a", "tracking", "joint 1 velocity"),
            "fig-4.11": ("test-b", "tracking", "joint 1 velocity"),
            "fig-4.12": ("test-a", "tracking", "joint 3 velocity"),
            "fig-4.13": ("test-b", "tracking", "joint 3 velocity"),
            "fig-4.14": ("test-a", "errors", "position rows"),
            "fig-4.15": ("test-b", "errors", "position rows"),
            "fig-4.16": ("test-a", "errors", "velocity rows"),
            "fig-4.17": ("test-b", "errors", "velocity rows")}


def _figure_finder(key):
    test, kind, panel = _FIGURES[key]

    def finder(ctx):
        folder = ctx.out / "figures"
        laws = ("lyapunov", "fixed", "thesis") if test == "test-a" else ("lyapunov", "fixed")
        stems = [f"{test}_{law}_{kind}.png" for law in laws]
        missing = [s for s in stems if not (folder / s).exists()]
        if missing:
            raise MissingDataError(", ".join(missing))
        return Finding(f"{panel} of `figures/{stems[0]}` (and {', '.join(laws[1:])}), with the "
                       "zoomed windows (a), (b)", QUALITATIVE, "a simulation, not the hardware run")
    return finder


for _key in _FIGURES:
    FINDERS[_key] = _figure_finder(_key)


@finds("claim-4.7-initial-spikes")
def _initial_spikes(ctx):
    s = _get(ctx, "control", "run_stats", ("test-a", "lyapunov"))
    return Finding(f"peak |q − q_d| {_mrad(s['peak_error_transient'])} mrad in t < 0.5 s vs "
                   f"{_mrad(s['peak_error_steady'])} after (Test A, lyapunov): no initial spikes",
                   QUALITATIVE, "the simulation starts on the trajectory, x(0) = x̂(0) = x_d(0); "
                   "the hardware starts with a bias")


@finds("claim-4.7-joint1-smaller-error")
def _joint_order(ctx):
    rows = _stable_rows(ctx)
    ok = [(sc, lbl) for sc, lbl in rows if _rms(ctx, sc, lbl)[0] < _rms(ctx, sc, lbl)[1]]
    return Finding(f"joint 1 < joint 3 in {len(ok)} of {len(rows)} stable rows",
                   _verdict(len(ok) == len(rows)),
                   "the ordering; M is diagonal here, so not by the thesis's propagation")


@finds("table-4.4")
def _table_4_4(ctx):
    best = _get(ctx, "control", "best")
    return Finding(f"{best['text']}; the printed law diverges", QUALITATIVE,
                   "simulation against hardware numbers")


@finds("claim-4.7-beats-earlier-works")
def _earlier(ctx):
    from itogen.runtime.control.report import EARLIER_WORKS

    best = min(v for pair in EARLIER_WORKS.values() for v in pair) * 1e-3
    rows = [(sc, lbl) for sc in TESTS for lbl in ("lyapunov (cd-ekf)", "fixed (cd-ekf)")]
    ok = all(v is not None and v < best for sc, lbl in rows for v in _rms(ctx, sc, lbl))
    return Finding(f"lyapunov and fixed are below every earlier-work number in both tests: "
                   f"{'yes' if ok else 'no'}; the printed law diverges", QUALITATIVE,
                   "earlier works are hardware without noise")


@finds("claim-4.7-noise-raises-rms")
def _noise_raises(ctx):
    labels = [lbl for lbl in STABLE if not any(_row(ctx, sc, lbl)["diverged"] for sc in TESTS)]
    up = [lbl for lbl in labels if all(b > a for a, b in zip(_rms(ctx, "test-a", lbl),
                                                             _rms(ctx, "test-b", lbl)))]
    return Finding(f"Test B > Test A on both joints for {len(up)} of {len(labels)} stable laws"
                   + (f" (not: {', '.join(sorted(set(labels) - set(up)))})"
                      if len(up) < len(labels) else ""),
                   _verdict(len(up) == len(labels)))


@finds("claim-4.8-beats-pd")
def _beats_pd(ctx):
    parts, ok = [], True
    for sc in TESTS:
        lyap, pd = _rms(ctx, sc, "lyapunov (cd-ekf)"), _rms(ctx, sc, "workbook (cd-ekf)")
        ok &= all(a < b for a, b in zip(lyap, pd))
        parts.append(f"{sc}: lyapunov {_mrad(lyap)} vs workbook PD {_mrad(pd)} mrad")
    return Finding("; ".join(parts), QUALITATIVE if ok else CONTRADICTED,
                   "for the lyapunov variant; the printed law diverges")
