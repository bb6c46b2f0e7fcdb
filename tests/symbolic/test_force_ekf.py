"""The EKF over [q; q̇; τ_ext] (symbolic/force/force_ekf.py): its prediction against a fine
integration, and τ̂_ext from noisy encoders and the commanded torque on a record whose τ_ext is
known."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from itogen.runtime.force.ekf import V_EPS
from itogen.runtime.force.momentum import lowpass_difference
from itogen.symbolic.force.force_ekf import force_drift, force_observer_step
from tests.symbolic.force_records import DT, run_force_ekf, run_momentum_observer, stepped_record

SIGMA_Q = 1e-4          # encoder noise [rad]
#: τ_ext's random-walk intensity [N·m·s^-½] the filter assumes. Swept on this record (RMS
#: error N·m, joint 1, free / contact): 0.05 → 0.0025 / 0.0036, 0.1 → 0.0045 / 0.0053,
#: 0.5 → 0.019 / 0.019, 2 → 0.062 / 0.057: faster and noisier as it grows. Estimating it (and
#: σ_w) from the record's innovations is the way to an honest 2σ band; here it is given.
SIGMA_F = 0.1


@pytest.fixture(scope="module")
def record():
    return stepped_record()


def test_prediction_is_the_arms_rosenbrock_step_extended(record):
    """With τ_ext held (1/T_c = 0) the prediction is the control loop's ROS2 step of the arm
    under τ + τ_ext, to rounding; a mean-reverting τ_ext decays by ROS2's stability function
    R(z) = (1 + (1 − 2γ)z)/(1 − γz)², z = −Δ/T_c (its rows are linear and decoupled); and the
    step is second order: its error against DOP853 falls ~1000× for Δ/10."""
    import casadi as ca

    from itogen.symbolic.stochastic.observers.cd_ekf import ROS2_GAMMA, rosenbrock_step

    ws, t, q, qd, tau, ext = record
    n, theta = ws.n, ws.model.param_nominal
    f0, x0 = np.array([0.4, -0.3]), np.r_[q[700], qd[700]]
    x, u, h = ca.SX.sym("x", 2 * n), ca.SX.sym("u", n), ca.SX.sym("h")
    arm = ca.Function("arm", [x, u, h], [rosenbrock_step(ws, x, u, h, ca.DM(theta))[0]])

    def predict(rate, dt, coulomb=(0.0, 0.0)):
        out = force_observer_step(ws)(
            z=np.full(n, np.nan), tau=tau[700], x_hat=np.r_[x0, f0], P=1e-6 * np.eye(3 * n),
            dt=dt, r_var=1e-8, sigma_w=np.zeros((n, n)), sigma_a=0.0, sigma_f=np.zeros(n),
            rate=rate, coulomb=np.asarray(coulomb), v_eps=V_EPS, theta=theta)
        assert float(out["skipped"]) == 1.0                      # NaN encoders: no update
        return np.array(out["x_next"]).ravel()

    held = predict(np.zeros(n), DT)
    np.testing.assert_allclose(held[:2 * n], np.array(arm(x0, tau[700] + f0, DT)).ravel(),
                               rtol=1e-13, atol=1e-15)
    np.testing.assert_array_equal(held[2 * n:], f0)
    rate, g = np.array([5.0, 50.0]), ROS2_GAMMA
    z = -rate * DT
    np.testing.assert_allclose(predict(rate, DT)[2 * n:],
                               f0 * (1 + (1 - 2 * g) * z) / (1 - g * z) ** 2, rtol=1e-13)
    xs, us = ca.SX.sym("xa", 3 * n), ca.SX.sym("ua", n)
    coulomb = np.array([0.3, 0.1])              # and with a dry friction in the drift
    drift = ca.Function("drift", [xs, us],
                        [force_drift(ws, xs, us, ca.DM(rate), ca.DM(coulomb), V_EPS,
                                     ca.DM(theta))])
    errors = []
    for dt in (DT, DT / 10):
        fine = solve_ivp(lambda s, y: np.array(drift(y, tau[700])).ravel(), (0, dt),
                         np.r_[x0, f0], method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]
        errors.append(np.abs(predict(rate, dt, coulomb) - fine).max())
    assert errors[0] / errors[1] > 500, errors                   # local error O(Δ³)
    assert np.abs(predict(rate, DT, coulomb) - predict(rate, DT)).max() > 1e-5


def test_external_torque_from_noisy_encoders(record):
    """τ̂_ext from q + N(0, σ_q²) and the commanded τ: no false force before the step, the
    step and the sine followed after it; the covariance's 2σ band covers the truth in most
    samples (the truth is a step, not the random walk the filter assumes)."""
    ws, t, q, qd, tau, ext = record
    rng = np.random.default_rng(7)
    z = q + SIGMA_Q * rng.standard_normal(q.shape)
    est, std = run_force_ekf(ws, z, tau, sigma_q=SIGMA_Q, sigma_f=SIGMA_F)
    free = (t > 0.2) & (t < 0.5)
    contact = t > 0.7
    rms_free = np.sqrt(np.mean(est[free] ** 2, axis=0))
    rms_contact = np.sqrt(np.mean((est[contact] - ext[contact]) ** 2, axis=0))
    covered = np.mean(np.abs(est[contact] - ext[contact]) <= 2 * std[contact])
    # Measured: free 0.0045 / 0.0034, contact 0.0053 / 0.0038 N·m, coverage 1.0 (the band is
    # conservative: the record has none of the process noise σ_w the filter allows for).
    assert np.all(rms_free < 0.01), rms_free
    assert np.all(rms_contact < 0.03 * np.abs(ext).max()), rms_contact
    assert covered >= 0.9, covered


def test_beats_the_best_tuned_momentum_observer_on_differenced_encoders(record):
    """The field's practice on the same noisy encoders: the momentum observer on low-passed
    differences, K_O and the cutoff tuned on the truth over a grid (5 × 4). The EKF, with its
    one round σ_f, has the smaller error in contact and in free motion (measured: contact
    0.0053 against 0.0162 N·m, free 0.0045 against 0.0162 on joint 1)."""
    ws, t, q, qd, tau, ext = record
    z = q + SIGMA_Q * np.random.default_rng(7).standard_normal(q.shape)
    free, contact = (t > 0.2) & (t < 0.5), t > 0.7

    def rms(est, mask, truth):
        return np.sqrt(np.mean((est[mask] - truth[mask]) ** 2, axis=0)).max()

    best = None
    for cutoff in (10, 20, 50, 100):
        v = lowpass_difference(z, DT, cutoff)
        for K_O in (5, 10, 25, 50, 100):
            r = run_momentum_observer(ws, z, v, tau, K_O)
            score = (rms(r, contact, ext), rms(r, free, 0 * ext))
            best = score if best is None or score[0] < best[0] else best
    est, _ = run_force_ekf(ws, z, tau, sigma_q=SIGMA_Q, sigma_f=SIGMA_F)
    assert rms(est, contact, ext) <= 0.9 * best[0], (rms(est, contact, ext), best)
    assert rms(est, free, 0 * ext) <= 0.9 * best[1], (rms(est, free, 0 * ext), best)


def test_the_smoother_halves_the_filters_error_and_covers_the_truth(record):
    """The RTS smoother over the force EKF's record (runtime.force.smoother.py) uses the
    samples after each one too: its τ̂_ext error is well below the filter's in free motion and
    in contact, and its own 2σ band still covers the truth. Measured (joint max, N·m): free
    0.0014 against the filter's 0.0046, contact 0.0021 against 0.0053 (and 0.0162 for the best
    tuned momentum observer on differences)."""
    from itogen.runtime.force.smoother import rts

    ws, t, q, qd, tau, ext = record
    n = ws.n
    z = q + SIGMA_Q * np.random.default_rng(7).standard_normal(q.shape)
    est, std, kept = run_force_ekf(ws, z, tau, sigma_q=SIGMA_Q, sigma_f=SIGMA_F, keep=True)
    x_s, P_s = rts(kept["x_post"], kept["P_post"], kept["x_next"], kept["P_next"],
                   kept["Phi"])
    smooth = x_s[:, 2 * n:]
    s_std = np.sqrt(np.diagonal(P_s, axis1=1, axis2=2)[:, 2 * n:])
    assert np.all(np.linalg.eigvalsh(P_s[::100]) > -1e-12)
    # The smoother sees the step coming (it is acausal) as the filter lags behind it: both
    # windows keep 0.05 s and more from the step at 0.5 s.
    free, contact = (t > 0.2) & (t < 0.45), t > 0.7

    def rms(e, mask, truth):
        return np.sqrt(np.mean((e[mask] - truth[mask]) ** 2, axis=0)).max()

    errors = {"filter": (rms(est, free, 0 * ext), rms(est, contact, ext)),
              "smoother": (rms(smooth, free, 0 * ext), rms(smooth, contact, ext))}
    assert errors["smoother"][0] <= 0.6 * errors["filter"][0], errors
    assert errors["smoother"][1] <= 0.6 * errors["filter"][1], errors
    covered = np.mean(np.abs(smooth[contact] - ext[contact]) <= 2 * s_std[contact])
    assert covered >= 0.9, covered
    assert np.all(s_std[contact] <= std[contact] + 1e-12)     # it knows more than the filter


def test_encoder_noise_by_maximum_likelihood(record):
    """σ_q alone fitted to the first second's innovations: the encoders' true 1e-4 rad within
    3 of its CRLB std (the in-memory step runs at ~0.2 ms a sample: the full fit is slow)."""
    from itogen.runtime.force.ekf import NoiseLevels, estimate_noise
    from itogen.symbolic.force.force_ekf import force_observer_step

    ws, t, q, qd, tau, ext = record
    z = q + SIGMA_Q * np.random.default_rng(7).standard_normal(q.shape)
    first = t < 1.0
    fit = estimate_noise(force_observer_step(ws), z[first], tau[first], dt=DT,
                         theta=ws.model.param_nominal,
                         start=NoiseLevels(sigma_q=3e-4, sigma_w=1e-4, sigma_f=0.24),
                         fit=("sigma_q",))
    log_std = fit["log_std"]["sigma_q"]
    assert 0 < log_std < 0.05, fit
    assert abs(np.log(fit["levels"].sigma_q / SIGMA_Q)) <= 3 * log_std, fit


@pytest.mark.slow
def test_noise_levels_by_maximum_likelihood(record):
    """σ_q and σ_f fitted to the record's innovations (runtime.force.ekf.py): σ̂_q is
    the encoders' true 1e-4 rad within 3 of its CRLB std (1.2 % measured on this record), σ̂_f
    lands where the stepped τ_ext needs it, and the filter run at the estimate follows the
    truth with its band covering it (115 s: the in-memory step is the SX virtual machine)."""
    from itogen.runtime.force.ekf import NoiseLevels, estimate_noise, run_filter, smooth
    from itogen.symbolic.force.force_ekf import force_observer_step

    ws, t, q, qd, tau, ext = record
    n, theta = ws.n, ws.model.param_nominal
    z = q + SIGMA_Q * np.random.default_rng(7).standard_normal(q.shape)
    step = force_observer_step(ws)
    fit = estimate_noise(step, z, tau, dt=DT, theta=theta,
                         start=NoiseLevels(sigma_q=3e-4, sigma_w=1e-4, sigma_f=1.0),
                         fit=("sigma_q", "sigma_f"))
    levels, log_std = fit["levels"], fit["log_std"]
    assert abs(np.log(levels.sigma_q / SIGMA_Q)) <= 3 * log_std["sigma_q"], fit
    assert 0 < log_std["sigma_q"] < 0.05 and 0 < log_std["sigma_f"] < 0.2, fit
    assert 0.02 < levels.sigma_f < 2.0, fit
    run = run_filter(step, z, tau, dt=DT, theta=theta, levels=levels, keep=True)
    smooth_est, smooth_std = smooth(run, n)
    contact = t > 0.7
    for est, std in ((run["tau_ext"], run["sigma"]), (smooth_est, smooth_std)):
        err = np.abs(est[contact] - ext[contact])
        assert np.sqrt(np.mean(err ** 2, axis=0)).max() < 0.05 * np.abs(ext).max()
        assert np.mean(err <= 2 * std[contact]) >= 0.9
