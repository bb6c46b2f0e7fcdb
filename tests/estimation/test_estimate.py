"""The slave-gain estimators on simulated Chapter 6 records (thesis §6.4, §6.7): the MLE against the
truth and its Cramér–Rao bound, IPOPT against the closed form, the environment force, the CRLB's
scaling and the numbers of the report's Chapter 6 (the chunked compiled evaluation that carries
them: test_compiled_evaluation.py).
"""

from __future__ import annotations

import numpy as np
import pytest

import itogen
from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.records import simulate_record
from itogen.runtime.core.scenario import load_scenario
from itogen.runtime.estimation.accuracy import (
    error_model,
    loglog_slope,
    monte_carlo,
    noise_to_signal,
    off_diagonal,
    spectral_radius,
    stationary_covariance,
    transient_covariance,
)
from itogen.runtime.estimation.estimate import (
    estimate,
    force_accuracy,
    force_estimate,
    sufficient_statistics,
)
from tests.estimation.conftest import ch6, truth_kappa

SEEDS = (0, 1, 2, 3, 4)


# -- the MLE against the truth ------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_ls_within_4_crlb_std(gen, seed):
    rec = simulate_record(gen, ch6(), seed=seed)
    est = estimate(gen, rec, method="ls")
    z = (est.kappa - truth_kappa(rec)) / np.sqrt(np.diag(est.crlb))
    assert np.all(np.abs(z) <= 4), z
    assert est.sigma_e_estimated and est.method == "ls"


@pytest.mark.parametrize("given", [False, True], ids=["sigma_estimated", "sigma_given"])
def test_nlp_equals_ls(gen, record, given):
    """IPOPT on −log p (6.28) reaches the closed-form MLE (6.29) to 1e-6 relative."""
    sigma = record.truth["sigma_e"] if given else None
    ls = estimate(gen, record, method="ls", sigma_e=sigma)
    nlp = estimate(gen, record, method="nlp", sigma_e=sigma)
    assert nlp.extra["ipopt_status"] == "Solve_Succeeded"
    assert np.linalg.norm(nlp.kappa - ls.kappa) <= 1e-6 * np.linalg.norm(ls.kappa)
    assert abs(nlp.sigma_e - ls.sigma_e) <= 1e-6 * ls.sigma_e
    assert nlp.sigma_e_estimated is (not given)
    np.testing.assert_allclose(nlp.crlb, ls.crlb, rtol=2e-6)


def test_nlp_diagonal_off_diagonals_are_exact_zeros(gen, record):
    """``structure="diagonal"`` fixes the off-diagonal gains at 0: they come back as 0.0."""
    est = estimate(gen, record, method="nlp", structure="diagonal")
    off = ~np.eye(gen.n, dtype=bool)
    assert np.all(est.Kp[off] == 0.0) and np.all(est.Kd[off] == 0.0), (est.Kp, est.Kd)


def test_nlp_diagonal_is_the_constrained_mle(gen, record):
    """The diagonal-gain estimate is the MLE restricted to the diagonal entries (closed form
    J₀[d, d]⁻¹ b₀[d] from the record's normal equations), and close to the unconstrained "ls"
    since the true off-diagonals are 0."""
    est = estimate(gen, record, method="nlp", structure="diagonal")
    ls = estimate(gen, record, method="ls")
    J0, b0, _ = sufficient_statistics(gen, record)
    d = np.concatenate([np.eye(gen.n, dtype=bool).ravel(order="F")] * 2)
    expected = np.linalg.solve(J0[np.ix_(d, d)], b0[d])
    np.testing.assert_allclose(est.kappa[d], expected, rtol=1e-6)
    std = np.sqrt(np.diag(ls.crlb))
    assert np.all(np.abs(est.kappa[d] - ls.kappa[d]) <= std[d]), (est.kappa, ls.kappa, std)


def test_structure_needs_nlp(gen, record):
    """The library names its parameters; the CLI spells them as its flags."""
    from itogen.runtime.core.arguments import flag

    with pytest.raises(ItogenError, match="structure diagonal needs method nlp") as info:
        estimate(gen, record, method="ls", structure="diagonal")
    assert info.value.spelt(flag) == "--structure diagonal needs --method nlp"


@pytest.mark.parametrize("seed", (0, 1, 2))
def test_sigma_e_estimate_within_2_percent(gen, seed):
    """σ̂_E on a 20 s record: 4·10⁴ residuals, relative sd 1/√(2·4·10⁴) ≈ 0.35 %."""
    rec = simulate_record(gen, ch6(), seed=seed)
    assert rec.samples * rec.dt == pytest.approx(20.0)
    est = estimate(gen, rec, method="ls")
    assert abs(est.sigma_e / rec.truth["sigma_e"] - 1) <= 0.02


def test_force_estimate_tracks_W(gen, record):
    """Ŵ (6.31) correlates with the W that drove the slave at ≥ 0.999 in every joint; with σ_E
    given, Ŵ − W = −X̃(κ̂ − κ)/σ_E exactly, so Σ‖Ŵ − W‖² = (κ̂ − κ)ᵀ CRLB⁻¹ (κ̂ − κ)."""
    est = estimate(gen, record, method="ls")
    force = force_estimate(gen, record, est)
    W = record.truth["W"][:, 2:]
    acc = force_accuracy(force["W_hat"], W)
    assert min(acc["correlation"]) >= 0.999, acc
    np.testing.assert_allclose(force["tau_E_hat"],
                               est.sigma_e * force["W_hat"] / np.sqrt(record.dt), rtol=1e-15)
    known = estimate(gen, record, method="ls", sigma_e=record.truth["sigma_e"])
    err = force_estimate(gen, record, known)["W_hat"] - W
    dk = known.kappa - truth_kappa(record)
    assert np.sum(err**2) == pytest.approx(dk @ np.linalg.solve(known.crlb, dk), rel=1e-6)


# -- the Cramér–Rao bound -----------------------------------------------------------------------


@pytest.mark.parametrize("sigmas", [
    (1e-5, 1e-4),
    pytest.param((1e-4, 1e-3), marks=pytest.mark.xfail(strict=True, reason=(
        "joint 3 leaves the linear regime at σ_E = 1e-3: its error is a nearly undamped "
        "gravity pendulum (ω ≈ 9 rad/s, Kd = 0.01) whose δq3 departs from 10 × δq3(1e-4) by "
        "30–70 %, so J₀ ∝ σ_E² fails by 20–25 % in the joint-3 columns (joint 1: < 3 %)"))),
], ids=["1e-5_1e-4", "1e-4_1e-3"])
def test_crlb_independent_of_sigma_e(gen, sigmas):
    """The CRLB σ_E² J₀⁻¹ does not depend on σ_E: J₀ ∝ δq² ∝ σ_E². Same seed, so
    the same W drives both records."""
    low, high = (estimate(gen, simulate_record(gen, ch6(sigma_e=s), seed=3), method="ls")
                 for s in sigmas)
    ratio = np.diag(high.crlb) / np.diag(low.crlb)
    assert np.all(np.abs(ratio - 1) <= 0.03), ratio


def test_crlb_scales_as_one_over_samples(gen, tmp_path):
    """CRLB ∝ 1/N: records 4× longer halve the CRLB std (within 20 %).

    The per-record information of a lightly damped slave fluctuates with its correlation time
    (≈ 10 s for ch6's joints), so this uses well-damped gains (Kp = 4, Kd = 3: ≈ 0.7 s) and the
    mean CRLB of 8 records of 50 s and of 200 s, where the sampling spread is ≈ 5 %."""
    path = tmp_path / "damped.toml"
    path.write_text("[gains]\nKp = [[4.0, 0.0], [0.0, 4.0]]\nKd = [[3.0, 0.0], [0.0, 3.0]]\n")
    sc = load_scenario(str(path), kind="ch6")
    short, long = (np.mean([np.diag(estimate(gen, simulate_record(gen, sc, samples=N,
                                                                  seed=seed0 + k)).crlb)
                            for k in range(8)], axis=0)
                   for N, seed0 in ((50_002, 0), (200_002, 50)))
    std_ratio = np.sqrt(short / long)
    assert np.all((std_ratio >= 1.6) & (std_ratio <= 2.4)), std_ratio


# -- the numbers of the report's Chapter 6 (§6.5, §6.7) ------------------------------------------


def test_off_diagonal_over_crlb_std():
    """κ = [vec Kp; vec Kd] column-major: for n = 2 the off-diagonals are κ[1, 2, 5, 6]; each is
    divided by the square root of its own CRLB diagonal entry (off-diagonal covariances and the
    diagonal gains play no part)."""
    kappa = np.array([1.7, 0.3, -0.2, 0.6, 0.31, 0.05, -0.004, 0.009])
    std = np.array([0.1, 0.15, 0.4, 0.2, 0.05, 0.025, 0.002, 0.01])
    crlb = np.diag(std**2) + 1e-5 * (1 - np.eye(8))
    off = off_diagonal(kappa, crlb, 2)
    assert off["index"].tolist() == [1, 2, 5, 6]
    np.testing.assert_allclose(off["value"], [0.3, -0.2, 0.05, -0.004])
    np.testing.assert_allclose(off["crlb_std"], [0.15, 0.4, 0.025, 0.002])
    np.testing.assert_allclose(off["over_crlb_std"], [2.0, -0.5, 2.0, -2.0])


def test_off_diagonal_of_an_estimate(gen, record):
    """On a record, the off-diagonal entries are those of K̂p, K̂d and ratio = value / std."""
    est = estimate(gen, record, method="ls")
    off = off_diagonal(est.kappa, est.crlb, gen.n)
    sp, sd = est.crlb_std()
    np.testing.assert_array_equal(off["value"], [est.Kp[1, 0], est.Kp[0, 1], est.Kd[1, 0],
                                                 est.Kd[0, 1]])
    np.testing.assert_allclose(off["crlb_std"], [sp[1, 0], sp[0, 1], sd[1, 0], sd[0, 1]])
    np.testing.assert_allclose(off["over_crlb_std"], off["value"] / off["crlb_std"])


def test_spectral_radius_thesis_gains_above_one_ch6_long_below():
    """The error model (6.44) with the thesis's Kd[3,3] = 0.01 is unstable; with ch6-long's
    0.2 it is stable, and then (and only then) a stationary covariance exists."""
    gen = itogen.load("phantom_omni")
    A, G = error_model(gen, load_scenario("ch6", kind="ch6"))
    assert spectral_radius(A) > 1
    assert stationary_covariance(A, G) is None
    A, G = error_model(gen, load_scenario("ch6-long", kind="ch6"))
    assert spectral_radius(A) < 1
    C = stationary_covariance(A, G)
    np.testing.assert_allclose(C, A @ C @ A.T + G @ G.T, rtol=1e-9, atol=0)


def test_spectral_radius_of_a_known_matrix():
    """A rotation scaled by r has eigenvalues r·e^{±iφ}: radius r."""
    phi, r = 0.3, 1.02
    A = r * np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    assert spectral_radius(A) == pytest.approx(r, rel=1e-12)


@pytest.mark.parametrize("steps", [1, 2, 7, 64, 1000])
def test_transient_covariance_equals_the_recursion(steps):
    """C_q[n] of (6.54) by doubling equals the recursion C[n+1] = A C[n] Aᵀ + G Gᵀ from 0."""
    rng = np.random.default_rng(steps)
    A = rng.standard_normal((4, 4))
    A *= 1.001 / spectral_radius(A)               # slightly unstable: grows, still finite
    G = rng.standard_normal((4, 2))
    C = np.zeros((4, 4))
    for _ in range(steps):
        C = A @ C @ A.T + G @ G.T
    np.testing.assert_allclose(transient_covariance(A, G, steps), C, rtol=1e-10,
                               atol=1e-12 * np.abs(C).max())


def test_transient_covariance_tends_to_the_stationary():
    A = np.array([[0.9, 0.1], [0.0, 0.5]])
    G = np.array([[0.2], [1.0]])
    np.testing.assert_allclose(transient_covariance(A, G, 2000), stationary_covariance(A, G),
                               rtol=1e-12)


def test_noise_to_signal_by_hand():
    """n = 1, A = diag(a, b), G = [g1; g2]: the stationary position variance is g1²/(1 − a²),
    so E‖δq_s(∞)‖² / ‖q_m(∞)‖² = g1² / ((1 − a²) q²)."""
    a, b, g1, g2, q = 0.8, 0.5, 0.3, 2.0, 0.4
    C = stationary_covariance(np.diag([a, b]), np.array([[g1], [g2]]))
    assert noise_to_signal(C, q**2) == pytest.approx(g1**2 / ((1 - a**2) * q**2), rel=1e-12)
    assert noise_to_signal(None, q**2) is None          # unstable: no limit
    assert noise_to_signal(C, 0.0) is None               # master at 0: not finite


def test_loglog_slope_recovers_known_slopes():
    """std = c N^s per column (s = −½, −1, −1.4) is fitted exactly; with 5 % log-normal noise
    on 6 lengths over two decades the fit is within 0.05."""
    N = np.array([1e4, 3e4, 1e5, 3e5, 1e6, 2e6])
    slopes = np.array([-0.5, -1.0, -1.4])
    values = np.array([2.0, 0.5, 7.0]) * N[:, None] ** slopes
    np.testing.assert_allclose(loglog_slope(N, values), slopes, atol=1e-12)
    noisy = values * np.exp(0.05 * np.random.default_rng(3).standard_normal(values.shape))
    assert np.all(np.abs(loglog_slope(N, noisy) - slopes) <= 0.05)
    assert loglog_slope(N, values[:, 0]) == pytest.approx([-0.5])


# -- Monte Carlo efficiency (thesis §6.7) -------------------------------------------------------


def test_monte_carlo_sanity(gen):
    """60 records of 20 s: every variance / CRLB in [0.5, 2] and |bias| < 1 CRLB std.

    Loose on purpose: with 60 records the sampling sd of a variance ratio is √(2/59) ≈ 0.18, so
    [0.8, 1.25] would fail by chance in some of the 8 entries; the tight efficiency claim is
    :func:`test_monte_carlo_efficiency` (slow)."""
    mc = monte_carlo(gen, ch6(), trials=60, samples=20_002, progress=False)
    assert mc["var_ratio_std"] == pytest.approx(np.sqrt(2 / 59))
    var, bias = mc["var_over_crlb"], mc["bias_over_crlb_std"]
    assert var.shape == bias.shape == (8,)
    assert np.all((var >= 0.5) & (var <= 2)), var
    assert np.all(np.abs(bias) < 1), bias


@pytest.mark.slow
def test_monte_carlo_efficiency(gen):
    """400 records of 100 s with the thesis gains: the MLE is efficient and unbiased, variance /
    CRLB in [0.8, 1.25] (sampling sd √(2/399) ≈ 0.07) and |bias| < 0.2 CRLB std (sd 0.05)."""
    mc = monte_carlo(gen, ch6(), trials=400, samples=100_002, progress=False)
    var, bias = mc["var_over_crlb"], mc["bias_over_crlb_std"]
    assert np.all((var >= 0.8) & (var <= 1.25)), var
    assert np.all(np.abs(bias) < 0.2), bias


@pytest.mark.parametrize("name", ["ch6", "ch6-long"])
def test_joint_3_anti_damping_explains_the_spectral_radius(gen, name):
    """The report's reason for ρ(A) > 1 with the thesis's gains: the explicit step of (6.9)
    acts on joint 3 as a damping −ω²Δ. Read from A's stiffness entry, that number predicts
    ρ(A) (as Kd + 2 ln ρ / Δ) to 1e-3 relative; it exceeds the thesis's Kd, not ch6-long's."""
    from itogen.runtime.estimation.report import _anti_damping

    sc = load_scenario(name, kind="ch6")
    A, _ = error_model(gen, sc)
    anti = _anti_damping(A, sc, gen.n, sc.data["dt"], spectral_radius(A))
    assert anti["from_radius"] == pytest.approx(anti["omega2_dt"], rel=1e-3)
    assert (anti["omega2_dt"] > anti["Kd"]) == (name == "ch6")
    assert (spectral_radius(A) > 1) == (name == "ch6")
