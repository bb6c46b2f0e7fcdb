"""Inventory finders of the thesis's chapter 6: the master–slave estimates, the force, the CRLB and
its scaling (data: the estimation capability's
:class:`~runtime.estimation.report.EstimationResults`, the checks).
"""

from __future__ import annotations

import numpy as np

from itogen.runtime.report.finders import (
    CONTRADICTED,
    QUALITATIVE,
    REPRODUCED,
    Finding,
    MissingDataError,
    _check,
    _get,
    _verdict,
    finds,
)

# -- chapter 6 --------------------------------------------------------------------------------


def _est(ctx, *path):
    return _get(ctx, "estimation", *path)


@finds("eq-6.6", "eq-6.9", "eq-6.27")
def _regression(ctx):
    c = _check(ctx, "regression_equals_printed_6.26")
    return Finding(f"the slave's discrete model and its regression (6.26) = the generated normal "
                   f"equations to {c.value:.1g}", _verdict(c.passed),
                   "with the sign of X fixed")


@finds("eq-6.29")
def _mle(ctx):
    c = _check(ctx, "mle_nlp_equals_ls")
    return Finding(f"IPOPT on −log p = the closed-form MLE to {c.value:.1g}", _verdict(c.passed),
                   "with the exact L[n], not L = I₂")


@finds("eq-6.24")
def _linearized(ctx):
    shift = _est(ctx, "linearized_shift_max_crlb_std")
    return Finding(f"the linearised estimator differs from the exact MLE by up to {shift:.2f} "
                   "CRLB std (its O(δq) bias), 20 s record", REPRODUCED if shift < 3
                   else QUALITATIVE)


@finds("eq-6.31", "claim-6.5-force-tracks")
def _force(ctx):
    f = _est(ctx, "force_20s")
    return Finding(f"RMS(Ŵ − W) = {f['rms_error']:.3g} (W of unit variance), correlation "
                   f"{' / '.join(f'{c:.5f}' for c in f['correlation'])}, 20 s record",
                   _verdict(min(f["correlation"]) > 0.99))


@finds("claim-6.4.2-small-in-probability")
def _small(ctx):
    c = _check(ctx, "mle_within_4_crlb_std_and_force_correlation")
    return Finding(c.detail, _verdict(c.passed))


@finds("claim-6.5-noise-0.01")
def _noise(ctx):
    return Finding(f"σ_E² = 0.01 gives {_est(ctx, 'thesis_noise')}; itogen uses σ_E = 1e-4",
                   CONTRADICTED, "the thesis's estimates cannot come from that noise level")


@finds("eq-6.37")
def _estimates(ctx):
    from itogen.runtime.estimation.report import THESIS_ESTIMATE

    r = _est(ctx, "records")[-1]
    n = _est(ctx, "n")
    diag = [k * n + k for k in range(n)]
    thesis = np.concatenate([THESIS_ESTIMATE["Kp"], THESIS_ESTIMATE["Kd"]])
    index = diag + [n * n + i for i in diag]
    z = [(t - r["truth"][i]) / r["crlb_std"][i] for t, i in zip(thesis, index)]
    off = r["off_diagonal"]
    far = max(off, key=lambda k: abs(off[k]["over_crlb_std"]))
    return Finding(f"the thesis's diagonal estimates are {', '.join(f'{v:+.1f}' for v in z)} CRLB "
                   f"std of a {r['duration_s']:.0f} s record from the truth (plausible); its exact "
                   f"off-diagonal zeros are not what an unconstrained MLE gives (ours: {far} = "
                   f"{off[far]['value']:.3g}, {abs(off[far]['over_crlb_std']):.1f} std)",
                   QUALITATIVE, "record length not stated; zeros only from a diagonal-"
                   "constrained estimate")


@finds("fig-6.6", "fig-6.7", "fig-6.8", "claim-6.5-error-converges")
def _figures_6(ctx):
    folder = ctx.out / "figures"
    names = ("ch6_trajectories.png", "ch6_force.png")
    if not all((folder / n).exists() for n in names):
        raise MissingDataError("ch6 figures")
    f = _est(ctx, "force_20s")
    return Finding(f"`figures/ch6_trajectories.png`, `figures/ch6_force.png`; Ŵ − W stays at RMS "
                   f"{f['rms_error']:.2g}: it scales with δq (6.31) rather than converging to 0",
                   QUALITATIVE, "a simulation of the thesis's set-up")


@finds("eq-6.46", "eq-6.51", "eq-6.55")
def _crlb(ctx):
    c = _check(ctx, "crlb_analytic_vs_observed")
    return Finding(f"{c.detail}", REPRODUCED if c.passed else CONTRADICTED,
                   "on the stable ch6-long gains; with the thesis's gains (6.55) has no "
                   "stationary covariance (row claim-6.7.3-stable)")


@finds("claim-6.7.1-unbiased", "claim-6.8-efficient")
def _efficiency(ctx):
    c = _check(ctx, "mle_monte_carlo_efficiency")
    return Finding(c.detail, _verdict(c.passed))


@finds("claim-6.7.2-force-second-order")
def _second_order(ctx):
    f = _est(ctx, "force_20s")
    return Finding(f"RMS(Ŵ − W) = {f['rms_error']:.3g} of W's unit RMS; its size is set by "
                   "K − K̂ (row claim-6.7.3-force-bound), not tested as a rate in ‖W‖",
                   QUALITATIVE)


@finds("claim-6.7.2-nsr")
def _nsr(ctx):
    nsr = _est(ctx, "stability", "noise_to_signal")
    rho = _est(ctx, "stability", "spectral_radius")
    return Finding(f"thesis gains: does not exist (ρ(A) = {rho['ch6']:.7f} > 1, E‖δq_s‖² grows "
                   f"without limit); stable ch6-long: {nsr['ch6-long']:.2g} (measured "
                   f"{_est(ctx, 'stability', 'noise_to_signal_measured', 'ch6-long'):.2g})",
                   CONTRADICTED if nsr["ch6"] is None else REPRODUCED,
                   "about the thesis's own gains; the signal is the master's mean square")


@finds("claim-6.7.2-rate")
def _rate(ctx):
    s = _est(ctx, "scaling")
    slopes = np.concatenate([s["ch6"]["crlb"], s["ch6"]["monte_carlo"]])
    ok = bool(np.all(np.abs(slopes + 0.5) < 0.15))
    return Finding(f"thesis gains: std ∝ N^s with s ∈ [{slopes.min():.2f}, {slopes.max():.2f}] "
                   f"(N = 1e4–1e5), faster than N^−½: the information grows faster than N while "
                   f"δq's variance rises", _verdict(ok),
                   "the thesis's own gains; stable gains approach −½ (row claim-6.7.3-consistent)")


@finds("claim-6.7.3-stable")
def _stable(ctx):
    rho = _est(ctx, "stability", "spectral_radius")
    return Finding(f"ρ(A) = {rho['ch6']:.7f} with the thesis's gains (e-fold growth every "
                   f"{_est(ctx, 'stability', 'e_fold_time_s'):.0f} s); ch6-long "
                   f"{rho['ch6-long']:.7f}",
                   _verdict(rho["ch6"] < 1), "the statement is right; the thesis's own gains "
                   "violate its premise")


@finds("claim-6.7.3-consistent")
def _consistent(ctx):
    s = _est(ctx, "scaling", "ch6-long")
    slopes = np.concatenate([s["crlb"], s["monte_carlo"]])
    return Finding(f"ch6-long, N = {s['fit_lengths'][0]:.0e}–{s['fit_lengths'][-1]:.0e}: slopes "
                   f"{slopes.min():.2f} … {slopes.max():.2f} (−½ expected)",
                   _verdict(bool(np.all(slopes < -0.3))), "on stable gains")


@finds("claim-6.7.3-force-bound")
def _force_bound(ctx):
    """Σₙ‖Ŵ − W‖² = (κ − κ̂)ᵀ J₀ (κ − κ̂)/σ_E² (6.31), so its mean is ≥ tr(J₀ CRLB)/σ_E² = 2n²:
    proportional to the CRLB, as the thesis says; measured on the 20 s record."""
    n = _est(ctx, "n")
    samples = _est(ctx, "records")[0]["samples"]
    rms = _est(ctx, "force_20s", "rms_error")
    total = rms**2 * n * (samples - 2)
    bound = 2 * n * n
    return Finding(f"Σ‖Ŵ − W‖² over the 20 s record = {total:.3g}; the CRLB gives E Σ‖Ŵ − W‖² ≥ "
                   f"tr(J₀ · CRLB)/σ_E² = 2n² = {bound} (one record: a χ²({bound}) draw)",
                   QUALITATIVE, "one record; the bound is on the mean")
