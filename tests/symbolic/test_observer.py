"""The state observers: CD-EKF, Kalman–Bucy (eqs. 3.4–3.10, 4.13–4.18), low-pass differentiator.

Properties with hypothesis (P stays symmetric positive semidefinite), independent references
(a numpy linear Kalman update, a numpy RK4 step of psi, scipy's bilinear transform), and the
non-finite-measurement guard of every observer, in memory and in the generated C.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from itogen.symbolic.codegen.workspace import GenerateOptions, Workspace
from itogen.symbolic.control import observer_specs
from itogen.symbolic.dynamics.models import phantom_omni
from itogen.symbolic.stochastic.observers.lowpass import lowpass_coefficients
from tests.helpers import assert_close, joint_vectors, rates, vectors, workspace

#: Servo sample time [s] and the test-a.toml values used as defaults below.
DT = 1e-3
SIGMA_W = 1e-3
#: Σ_w = σ_w I, the generated functions' torque-noise factor (2 × 2).
SIGMA = SIGMA_W * np.eye(2)
R_VAR = 1e-7
OMEGA_C, ZETA_C = 2 * np.pi * 50, 0.9
#: Joint rate bound [rad/s]: the Phantom's workbook limit (thesis §4.4 (iii)).
QDOT_MAX = 20.0
#: Rounding tolerance for a few dozen floating-point operations, relative to their size.
ROUNDING = 1e-12
#: test-a.toml's P(0) = diag(p_position I, p_velocity I).
P0 = np.diag([1e-6, 1e-6, 1e-4, 1e-4])
#: Non-finite measurements, per joint: NaN, ±inf, in one joint or both.
BAD_Z = [[np.nan, 0.1], [0.1, np.inf], [-np.inf, np.nan], [np.nan, np.nan]]


@pytest.fixture(scope="module")
def model():
    return phantom_omni()


@pytest.fixture(scope="module")
def fns(model) -> dict:
    """The observer Functions of the Phantom model by name."""
    ws = Workspace(model, GenerateOptions(observers=("kalman-bucy",)))
    return {f.name(): f for f in observer_specs.generated(ws)["observer"]}


def call(fn, *args):
    """Outputs of a Function as a list of numpy arrays."""
    out = fn(*args)
    return [np.array(v) for v in out] if isinstance(out, tuple) else [np.array(out)]


@st.composite
def covariances(draw, n2=4, log_min=-12.0, log_max=-1.0):
    """SPD matrices Q diag(λ) Qᵀ with λ spread over [10^log_min, 10^log_max]."""
    logs = draw(st.lists(st.floats(log_min, log_max), min_size=n2, max_size=n2))
    entries = draw(st.lists(st.floats(-1, 1), min_size=n2 * n2, max_size=n2 * n2))
    Q, _ = np.linalg.qr(np.array(entries).reshape(n2, n2) + 2 * np.eye(n2))
    P = Q @ np.diag(10.0 ** np.array(logs)) @ Q.T
    return (P + P.T) / 2


@st.composite
def states(draw, model):
    """x = [q; qdot] with q in the model's range and |qdot| ≤ QDOT_MAX."""
    q = draw(joint_vectors(model))
    return np.concatenate([q, draw(rates(model.n, QDOT_MAX))])


def assert_psd(P, what):
    """Exactly symmetric, and eigenvalues ≥ −ROUNDING · λ_max."""
    assert np.array_equal(P, P.T), f"{what} not symmetric: {P}"
    eig = np.linalg.eigvalsh(P)
    assert eig[0] >= -ROUNDING * eig[-1], f"{what} not PSD: eigenvalues {eig}"


# -- CD-EKF update ---------------------------------------------------------------------------


@settings(max_examples=150)
@given(data=st.data(), P=covariances(), log_r=st.floats(-10, -3))
def test_ekf_correct_keeps_P_symmetric_psd(model, fns, data, P, log_r):
    x = data.draw(states(model), label="x_hat")
    z = x[:2] + data.draw(vectors([-1e-2] * 2, [1e-2] * 2), label="innovation")
    _, P_post, skipped = call(fns["ekf_correct"], z, x, P, 10.0**log_r)
    assert skipped.item() == 0
    assert_psd(P_post, "P_post")


@settings(max_examples=60)
@given(data=st.data(), P=covariances(), sigma_w=st.floats(0.0, 1e-2),
       tau=vectors([-0.45] * 2, [0.45] * 2))
def test_ekf_propagate_keeps_P_symmetric_psd(model, fns, data, P, sigma_w, tau):
    """For any process noise, none included: P⁻ = Φ P Φᵀ + Q_d is a congruence plus a PSD
    term (one RK4 step of the Riccati ODE, which this replaced, left the PSD cone)."""
    x = data.draw(states(model), label="x_hat")
    x_next, P_next = call(fns["ekf_propagate"], x, P, tau, DT, sigma_w * np.eye(2), sigma_w,
                          model.param_nominal)
    assert np.all(np.isfinite(x_next))
    assert_psd(P_next, "P_next")


def test_ekf_propagate_keeps_rank_deficient_P_psd_without_noise(model, fns):
    P = np.diag([0.0, 1e-6, 0.0, 0.0])
    x = np.array([0.0, 0.3, 10.0, 10.0])
    _, P_next = call(fns["ekf_propagate"], x, P, [0.0, 0.0], DT, 0.0, 0.0, model.param_nominal)
    assert_psd(P_next, "P_next")


def numpy_kalman_update(x, P, z, r_var, n):
    """Textbook linear update: L = P Hᵀ(HPHᵀ+R)⁻¹, x⁺ = x + L(z − Hx), P⁺ = (I − LH)P."""
    H = np.hstack([np.eye(n), np.zeros((n, n))])
    S = H @ P @ H.T + r_var * np.eye(n)
    L = P @ H.T @ np.linalg.inv(S)
    return x + L @ (z - H @ x), (np.eye(2 * n) - L @ H) @ P


@settings(max_examples=100)
@given(data=st.data(), P=covariances(log_min=-8.0, log_max=-2.0), log_r=st.floats(-9, -3))
def test_ekf_correct_equals_textbook_kalman_update(model, fns, data, P, log_r):
    """H = [I 0] is linear, so the Joseph-form EKF update is the linear Kalman update."""
    x = data.draw(states(model), label="x_hat")
    z = x[:2] + data.draw(vectors([-1e-2] * 2, [1e-2] * 2), label="innovation")
    x_post, P_post, _ = call(fns["ekf_correct"], z, x, P, 10.0**log_r)
    x_ref, P_ref = numpy_kalman_update(x, P, z, 10.0**log_r, model.n)
    # Both are O(1)-conditioned functions of (x, P, z); S⁻¹ loses cond(S) ≤ 1e7 digits.
    cond = np.linalg.cond(P[:2, :2] + 10.0**log_r * np.eye(2))
    assert_close(x_post.ravel(), x_ref, 1e-15 * cond, np.abs(x).max() + 1e-2, "x_post")
    assert_close(P_post, P_ref, 1e-15 * cond, np.abs(P).max(), "P_post")


def test_ekf_correct_reference_at_a_fixed_point(fns):
    """One hand-checked case: P = diag(p, p, v, v), R = r I gives L = [p/(p+r) I; 0]."""
    p, v, r = 4e-6, 1e-4, 1e-6
    x, z = np.array([0.1, -0.2, 1.0, 2.0]), np.array([0.15, -0.25])
    x_post, P_post, skipped = call(fns["ekf_correct"], z, x, np.diag([p, p, v, v]), r)
    gain = p / (p + r)
    assert_close(x_post.ravel(), np.r_[x[:2] + gain * (z - x[:2]), x[2:]], 1e-15, 1.0,
                 "x_post")
    assert_close(np.diag(P_post), [p * r / (p + r)] * 2 + [v, v], 1e-15, v, "P_post")
    assert skipped.item() == 0


# -- non-finite measurements -------------------------------------------------------------------


@pytest.mark.parametrize("z", BAD_Z)
def test_ekf_correct_skips_non_finite_measurement(fns, z):
    x, P = np.array([0.1, 0.2, 0.5, -0.3]), np.diag([1e-6, 2e-6, 1e-4, 2e-4])
    x_post, P_post, skipped = call(fns["ekf_correct"], z, x, P, R_VAR)
    assert skipped.item() == 1
    assert np.array_equal(x_post.ravel(), x) and np.array_equal(P_post, P)


@pytest.mark.parametrize("z", BAD_Z)
def test_kalman_bucy_skips_non_finite_measurement(model, fns, z):
    """Without the measurement, the Kalman–Bucy step is pure prediction: 10 substeps of the
    EKF's prediction over Δ/10, here by the numpy twin (its ROS2 step, written by hand)."""
    from itogen.runtime.control import reference_numpy as twin

    x, P = np.array([0.1, 0.2, 0.5, -0.3]), np.diag([1e-6, 2e-6, 1e-4, 2e-4])
    tau, theta = np.array([0.01, -0.02]), model.param_nominal
    x_next, P_next, skipped = call(fns["kalman_bucy_propagate"], z, x, P, tau, DT, SIGMA,
                                   0.0, R_VAR, theta)
    assert skipped.item() == 1
    assert np.all(np.isfinite(x_next)) and np.all(np.isfinite(P_next))
    x_ref, P_ref = x, P
    for _ in range(10):
        x_ref, P_ref = twin.ekf_propagate(x_ref, P_ref, tau, DT / 10, [SIGMA_W] * 2,
                                          theta.tolist())
    assert_close(np.ravel(x_next), x_ref, ROUNDING, np.abs(x).max(), "x_next")
    assert_close(P_next, P_ref, ROUNDING, np.abs(P_ref).max(), "P_next")


def test_kalman_bucy_uses_a_finite_measurement(model, fns):
    """The same step with a finite z moves x̂ towards z and shrinks the position variance."""
    x, P = np.array([0.1, 0.2, 0.5, -0.3]), P0
    z = x[:2] + 1e-3
    args = (x, P, [0.0, 0.0], DT, SIGMA, 0.0, R_VAR, model.param_nominal)
    x_meas, P_meas, skipped = call(fns["kalman_bucy_propagate"], z, *args)
    x_free, P_free, _ = call(fns["kalman_bucy_propagate"], [np.nan, np.nan], *args)
    assert skipped.item() == 0
    assert np.all(x_meas[:2] > x_free[:2])
    assert np.all(np.diag(P_meas)[:2] < np.diag(P_free)[:2])


@pytest.mark.parametrize("p_position", [1e-5, 1e-3, 1.0])
def test_kalman_bucy_stays_finite_for_a_larger_initial_position_variance(model, fns,
                                                                          p_position):
    """RK4 substeps of (4.14) returned NaN from p_position = 2e-6 at Test A's R (h·p/(R dt) ≥
    2 overshoots P below zero); the split substeps take any P."""
    x, P = np.array([0.1, 0.2, 0.5, -0.3]), np.diag([p_position] * 2 + [1e-4] * 2)
    out = call(fns["kalman_bucy_propagate"], x[:2] + 1e-3, x, P, [0.0, 0.0], DT, SIGMA,
               0.0, R_VAR, model.param_nominal)
    assert all(np.all(np.isfinite(o)) for o in out)
    assert_psd(out[1], "P_next")
    # The continuous update over Δ = the discrete one with R: P_qq ≈ R·p/(R + p) at most.
    assert np.all(np.diag(out[1])[:2] <= 1.1 * R_VAR * p_position / (R_VAR + p_position)
                  + 1e-9)


@pytest.mark.parametrize("z", BAD_Z)
def test_lowpass_correct_skips_non_finite_measurement(fns, z):
    x_prev, aux = np.array([0.1, 0.2, 0.5, -0.3]), np.array([1e-3, -2e-3, 3e-4, 4e-4])
    x_post, aux_next, skipped = call(fns["lowpass_correct"], z, x_prev, aux, DT, OMEGA_C,
                                     ZETA_C)
    assert skipped.item() == 1
    assert np.all(np.isfinite(x_post)) and np.all(np.isfinite(aux_next))
    assert np.array_equal(x_post[:2].ravel(), x_prev[:2])  # the last position is repeated
    # ... and the filter sees that position, as if it had been measured again.
    x_ref, aux_ref, _ = call(fns["lowpass_correct"], x_prev[:2], x_prev, aux, DT, OMEGA_C,
                             ZETA_C)
    assert np.array_equal(x_post, x_ref) and np.array_equal(aux_next, aux_ref)


@pytest.fixture(scope="module")
def generated():
    """The compiled generated Phantom model (session cache); skipped without a C compiler."""
    import itogen
    from itogen.runtime.core.compile import compiler

    if compiler() is None:
        pytest.skip("no C compiler")
    return itogen.load("phantom_omni")


@pytest.mark.parametrize("z", BAD_Z)
def test_generated_c_observers_skip_non_finite_measurement(generated, model, z):
    """The guard survives C compilation (|z| ≤ DBL_MAX is false for NaN and inf)."""
    x, P = np.array([0.1, 0.2, 0.5, -0.3]), np.diag([1e-6, 2e-6, 1e-4, 2e-4])
    x_post, P_post, skipped = call(generated.ekf_correct, z, x, P, R_VAR)
    assert skipped.item() == 1
    assert np.array_equal(x_post.ravel(), x) and np.array_equal(P_post, P)
    out = call(generated.kalman_bucy_propagate, z, x, P, [0.0, 0.0], DT, SIGMA, 0.0, R_VAR,
               model.param_nominal)
    assert out[2].item() == 1 and all(np.all(np.isfinite(o)) for o in out)
    out = call(generated.lowpass_correct, z, x, np.zeros(4), DT, OMEGA_C, ZETA_C)
    assert out[2].item() == 1 and all(np.all(np.isfinite(o)) for o in out)


# -- CD-EKF prediction -----------------------------------------------------------------------


def numpy_rk4(f, y, h):
    k1 = f(y)
    k2 = f(y + h / 2 * k1)
    k3 = f(y + h / 2 * k2)
    k4 = f(y + h * k3)
    return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@settings(max_examples=50)
@given(data=st.data(), tau=vectors([-0.45] * 2, [0.45] * 2))
def test_ekf_propagate_without_covariance_or_noise_is_rk4_of_psi(model, fns, data, tau):
    """The RK4 variant (the thesis's prediction, generated beside the default) is RK4."""
    x = data.draw(states(model), label="x_hat")
    theta = model.param_nominal
    psi = workspace(model).function("psi")
    x_next, P_next = call(fns["ekf_propagate_rk4"], x, np.zeros((4, 4)), tau, DT, 0.0, 0.0,
                          theta)
    x_ref = numpy_rk4(lambda y: np.array(psi(y, tau, theta)).ravel(), x, DT)
    assert_close(x_next.ravel(), x_ref, ROUNDING, np.abs(x).max() + 1.0, "x_next")
    assert np.array_equal(P_next, np.zeros((4, 4)))


@settings(max_examples=50)
@given(data=st.data(), tau=vectors([-0.45] * 2, [0.45] * 2))
def test_ekf_propagate_is_the_rosenbrock_step_of_the_twin(model, fns, data, tau):
    """The default prediction equals the numpy twin's ROS2 step and its Φ = R(ΔJ) congruence,
    written by hand with numpy's dense solves (W = I − γΔJ, no Schur complement)."""
    from itogen.runtime.control import reference_numpy as twin

    x = data.draw(states(model), label="x_hat")
    P = data.draw(covariances(), label="P")
    theta = model.param_nominal
    x_next, P_next = call(fns["ekf_propagate"], x, P, tau, DT, SIGMA, 0.0, theta)
    x_ref, P_ref = twin.ekf_propagate(x, P, tau, DT, [SIGMA_W] * 2, theta.tolist())
    assert_close(x_next.ravel(), x_ref, ROUNDING, np.abs(x).max() + 1.0, "x_next")
    assert_close(P_next, P_ref, ROUNDING, np.abs(P_ref).max(), "P_next")


def test_ekf_propagate_covariance_grows_by_process_noise(model, fns):
    """At rest (A ≈ constant over 1 ms) and P = 0: P_next ≈ G̃G̃ᵀ dt to first order."""
    x, theta = np.array([0.0, 0.0, 0.0, 0.0]), model.param_nominal
    tau = np.array(workspace(model).function("N")(x[:2], x[2:], theta)).ravel()  # hold still
    _, P_next = call(fns["ekf_propagate"], x, np.zeros((4, 4)), tau, DT, SIGMA, 0.0, theta)
    G = np.array(workspace(model).function("G")(x[:2], SIGMA, theta))
    expected = G @ G.T * DT
    # Higher-order terms are O(dt ‖A‖) ≈ 0.1 relative (‖∂F/∂q‖ ≈ α7/α6 ≈ 83 /s² here).
    assert_close(P_next[2:, 2:], expected, 0.15, np.abs(expected).max(), "velocity block")
    assert np.all(np.linalg.eigvalsh(P_next) >= 0)


# -- low-pass differentiator -------------------------------------------------------------------


@pytest.mark.parametrize(("omega_c", "zeta_c", "dt"),
                         [(OMEGA_C, ZETA_C, DT), (2 * np.pi * 20, 0.7, 1e-3),
                          (2 * np.pi * 100, 1.2, 5e-4)])
def test_lowpass_coefficients_equal_scipy_bilinear(omega_c, zeta_c, dt):
    b0, b1, b2, a1, a2 = lowpass_coefficients(dt, omega_c, zeta_c)
    bz, az = scipy.signal.bilinear([omega_c**2, 0.0], [1.0, 2 * zeta_c * omega_c, omega_c**2],
                                   fs=1 / dt)
    bz, az = bz / az[0], az / az[0]
    assert_close([b0, b1, b2], bz, ROUNDING, np.abs(bz).max(), "numerator")
    assert_close([1.0, a1, a2], az, ROUNDING, 1.0, "denominator")
    # Frequency response: the discrete filter at ω is the analog one at the prewarped
    # frequency (2/dt) tan(ω dt / 2); at low frequency it differentiates (H ≈ jω).
    freqs_hz = np.array([0.5, 5.0, 50.0, 200.0])
    w = 2 * np.pi * freqs_hz * dt
    _, h_ours = scipy.signal.freqz([b0, b1, b2], [1.0, a1, a2], worN=w)
    _, h_scipy = scipy.signal.freqz(bz, az, worN=w)
    warped = 2 / dt * np.tan(w / 2)
    s = 1j * warped
    h_analog = omega_c**2 * s / (s**2 + 2 * zeta_c * omega_c * s + omega_c**2)
    assert_close(np.abs(h_ours - h_scipy), np.zeros(4), ROUNDING, np.abs(h_scipy).max(), "H")
    assert_close(np.abs(h_ours - h_analog), np.zeros(4), ROUNDING, np.abs(h_analog).max(),
                 "H vs analog")
    # |H(jω)| = ω (1 + O(ω²/ω_c²)); the phase lead lags 90° by ≈ 2ζ_c ω/ω_c (≈ 1 % here).
    omega = 2 * np.pi * freqs_hz[0]
    assert abs(abs(h_ours[0]) - omega) < 1e-3 * omega
    assert abs(np.angle(h_ours[0]) - np.pi / 2) < 1.01 * 2 * zeta_c * omega / omega_c


def run_lowpass(fns, u, dt=DT, omega_c=OMEGA_C, zeta_c=ZETA_C):
    """Velocity outputs (n × K) of lowpass_correct over inputs u (n × K), started at rest."""
    aux = np.array(fns["lowpass_init"](u[:, 0], dt, omega_c, zeta_c)).ravel()
    x = np.concatenate([u[:, 0], np.zeros(u.shape[0])])
    out = []
    for k in range(u.shape[1]):
        x_post, aux_out, _ = call(fns["lowpass_correct"], u[:, k], x, aux, dt, omega_c, zeta_c)
        x, aux = x_post.ravel(), aux_out.ravel()
        out.append(x[u.shape[0]:])
    return np.array(out).T


def test_lowpass_time_response_equals_scipy_lfilter(fns):
    """The transposed direct form II of lowpass_correct is the filter of its coefficients."""
    t = np.arange(600) * DT
    u = np.vstack([0.3 * np.sin(2 * np.pi * 0.5 * t), 0.1 * np.sin(2 * np.pi * 40 * t + 0.5)])
    coeffs = lowpass_coefficients(DT, OMEGA_C, ZETA_C)
    b, a = np.array(coeffs[:3]), np.r_[1.0, coeffs[3:]]
    zi = np.array([scipy.signal.lfilter_zi(b, a) * u[j, 0] for j in range(2)])
    expected = np.array([scipy.signal.lfilter(b, a, u[j], zi=zi[j])[0] for j in range(2)])
    got = run_lowpass(fns, u)
    assert_close(got, expected, 1e-10, np.abs(expected).max(), "velocity")


@pytest.mark.parametrize("q0", [[0.0, 0.0], [0.3, -1.2], [1.7, 1.5]])
def test_lowpass_init_is_at_rest(fns, q0):
    """A constant input from the initial state gives zero velocity forever."""
    u = np.repeat(np.array(q0)[:, None], 1000, axis=1)
    v = run_lowpass(fns, u)
    b0 = lowpass_coefficients(DT, OMEGA_C, ZETA_C)[0]
    assert np.max(np.abs(v)) <= ROUNDING * b0 * max(np.abs(q0).max(), 1e-300)


@pytest.mark.parametrize("slope", [[1.0, -2.0], [0.01, 15.0]])
def test_lowpass_ramp_gives_its_slope(fns, slope):
    """q = v t: the Tustin differentiator's steady state is exactly v (DC gain of H/s is 1)."""
    t = np.arange(400) * DT
    u = np.array(slope)[:, None] * t[None, :]
    v = run_lowpass(fns, u)
    # The poles are at |z| ≈ 0.75 (ζ ω_c dt ≈ 0.28): 250 samples settle far below rounding.
    assert_close(v[:, 250:], np.repeat(np.array(slope)[:, None], 150, axis=1), 1e-10,
                 np.abs(slope).max(), "velocity")
    assert np.max(np.abs(v[:, 1] - np.array(slope))) > 1e-3 * np.abs(slope).max()  # not instant
