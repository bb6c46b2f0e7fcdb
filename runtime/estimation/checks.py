"""Chapter 6 checks: the estimators against each other, the printed regression, the CRLB."""

from __future__ import annotations

import math

import numpy as np

from itogen.runtime.core.checks import Check, claim, rel_error, with_memo
from itogen.runtime.core.memo import Memo

#: Monte Carlo of the efficiency check (thesis §6.7): thesis gains, records of 100 s.
MC_TRIALS = 400
MC_SAMPLES = 100_002


def _setup(name="ch6", samples=None, seed=0):
    from itogen.runtime.core.loader import load
    from itogen.runtime.core.records import simulate_record
    from itogen.runtime.core.scenario import load_scenario

    gen = load("phantom_omni", require_compiled=False)
    scenario = load_scenario(name, kind="ch6")
    return gen, scenario, simulate_record(gen, scenario, samples=samples, seed=seed)


def check_regression_printed() -> Check:
    """The generated whitened regression equals (6.26) as printed, whitened by Y⁻¹."""
    gen, _, rec = _setup(samples=200)
    worst = 0.0
    for k in range(0, rec.samples - 2, 17):
        args = {"qs0": rec.qs[:, k], "qs1": rec.qs[:, k + 1], "qs2": rec.qs[:, k + 2],
                "qm0": rec.qm[:, k], "qm1": rec.qm[:, k + 1], "qm2": rec.qm[:, k + 2],
                "tau_mo2": rec.tau[:, k + 2], "dt": rec.dt, "theta": gen.theta_nominal}
        terms = gen.regression_terms(**args, sigma_e=1.0)
        xi, X, Y = (np.array(terms[name]) for name in ("xi", "X", "Y"))
        normal = gen.normal_equations(**args)
        J0, b0 = (np.array(normal[name]) for name in ("J0", "b0"))
        Yi = np.linalg.inv(Y)
        worst = max(worst, rel_error(J0, (Yi @ X).T @ (Yi @ X)),
                    rel_error(b0.ravel(), ((Yi @ X).T @ (Yi @ xi)).ravel()))
    return claim("regression_equals_printed_6.26", "max relative error", worst, "≤", 1e-12,
                 "whitened normal-equation terms vs ξ, X, Y of (6.26) (sign of X fixed) "
                 "inverted numerically")


def check_nlp_equals_ls() -> Check:
    from itogen.runtime.estimation.estimate import estimate

    gen, _, rec = _setup()
    ls = estimate(gen, rec, method="ls")
    worst, statuses = 0.0, []
    for sigma in (None, rec.truth["sigma_e"]):
        nlp = estimate(gen, rec, method="nlp", sigma_e=sigma)
        statuses.append(nlp.extra["ipopt_status"])
        worst = max(worst, float(np.linalg.norm(nlp.kappa - ls.kappa) / np.linalg.norm(ls.kappa)))
        if sigma is None:
            worst = max(worst, abs(nlp.sigma_e - ls.sigma_e) / ls.sigma_e)
    return claim("mle_nlp_equals_ls", "max relative error", worst, "≤", 1e-6,
                 f"IPOPT on −log p vs the closed-form MLE (6.29), σ_E joint and given, "
                 f"{rec.samples} samples; IPOPT: {', '.join(statuses)}")


def check_within_crlb() -> Check:
    """On the thesis's gains (ch6, 20 s) every entry within 4 CRLB std; Ŵ tracks W."""
    from itogen.runtime.estimation.estimate import estimate, force_accuracy, force_estimate

    gen, sc, rec = _setup()
    est = estimate(gen, rec, method="ls")
    truth = np.concatenate([rec.truth["Kp"].ravel(order="F"), rec.truth["Kd"].ravel(order="F")])
    z = float(np.max(np.abs(est.kappa - truth) / np.sqrt(np.diag(est.crlb))))
    corr = min(force_accuracy(force_estimate(gen, rec, est)["W_hat"],
                              rec.truth["W"][:, 2:])["correlation"])
    return claim("mle_within_4_crlb_std_and_force_correlation", "max |K̂ − K| / CRLB std", z,
                 "≤", 4.0, f"over the {truth.size} gains; min correlation of Ŵ with W = "
                 f"{corr:.6f}; ch6, seed 0", also={"corr(Ŵ, W) ≥ 0.999": corr >= 0.999})


def check_thesis_gains_unstable() -> Check:
    """Finding: with Kd[3,3] = 0.01 the slave's discrete model (6.9) is unstable."""
    from itogen.runtime.estimation.accuracy import analytic_crlb

    gen, sc, _ = _setup(samples=10)
    radius = analytic_crlb(gen, sc, 1)["spectral_radius"]
    rate = math.log(radius) / sc.data["dt"]
    return claim("ch6_thesis_gains_discrete_slave_unstable", "spectral radius of A", radius,
                 ">", 1.0,
                 f"spectral radius of A (6.44) at the master's rest point = {radius:.7f} > 1: "
                 f"δq grows e-fold every {1 / rate:.0f} s, so (6.55) has no stationary "
                 "covariance; passes when detected")


def check_crlb_analytic() -> Check:
    """Observed CRLB (J₀⁻¹ of a record) vs the analytic (6.55) at a fixed master point."""
    from itogen.runtime.estimation.accuracy import analytic_crlb
    from itogen.runtime.estimation.estimate import estimate

    gen, sc, rec = _setup("ch6-long", samples=200_002, seed=1)
    observed = np.diag(estimate(gen, rec, method="ls").crlb)
    analytic = np.diag(analytic_crlb(gen, sc, rec.samples)["crlb"])
    ratio = analytic / observed
    worst = float(np.max(np.abs(np.log2(ratio))))
    return claim("crlb_analytic_vs_observed", "worst factor between them", 2.0 ** worst, "≤",
                 2.0,
                 "analytic CRLB (6.55, LTI model at the master's rest point) / observed "
                 f"σ_E² J₀⁻¹ per entry: {np.array2string(ratio, precision=2)} "
                 "(ch6-long, 200 s); within a factor 2 — the master moves, the model does not")


def check_monte_carlo(memo: Memo) -> Check:
    """The MLE's efficiency over :data:`MC_TRIALS` records, kept in ``memo`` (the report's
    Chapter 6 section takes them for its thesis-gain point at :data:`MC_SAMPLES`)."""
    from itogen.runtime.estimation.accuracy import monte_carlo

    gen, sc, _ = _setup(samples=10)
    mc = monte_carlo(gen, sc, trials=MC_TRIALS, samples=MC_SAMPLES, memo=memo)
    var, bias = mc["var_over_crlb"], mc["bias_over_crlb_std"]
    return claim("mle_monte_carlo_efficiency", "smallest variance / CRLB", np.min(var), "≥", 0.8,
                 f"{MC_TRIALS} records of {MC_SAMPLES} samples, thesis gains: variance / CRLB "
                 f"per entry {np.array2string(var, precision=2)} (in [0.8, 1.25], sampling "
                 f"sd {mc['var_ratio_std']:.2f}); bias / CRLB std "
                 f"{np.array2string(bias, precision=2)}",
                 also={"variance / CRLB ≤ 1.25": np.all(var <= 1.25),
                       "|bias| / CRLB std < 0.2": np.all(np.abs(bias) < 0.2)})


def estimation_checks(*, quick: bool = False, memo: Memo | None = None):
    """The Chapter 6 checks; the Monte Carlo one (not in a quick run) keeps its records in
    ``memo`` (the run's; without one, a memo of these checks')."""
    checks = [check_regression_printed, check_nlp_equals_ls, check_within_crlb,
              check_thesis_gains_unstable, check_crlb_analytic]
    memo = Memo() if memo is None else memo
    return checks if quick else [*checks, with_memo(check_monte_carlo, memo)]
