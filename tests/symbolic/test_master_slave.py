"""The generated master–slave model (6.9) and its regression (6.26), against hand-written numpy.

Every reference here is written from thesis §6.3–6.4 with numpy and the model's own M(q),
N(q, qdot) (``RobotModel.M``/``RobotModel.N``); the generated functions under test are the
compiled ``slave_sim``, ``master_torque``, ``regression_terms``, ``normal_equations``,
``linearized_normal_equations``, ``whitened_residual`` and ``slave_error_model``, and the
serialized per-sample ``slave_step`` (``generated/<model>/slave_step.casadi``: it is the base of
``slave_sim`` and not exposed as a loaded Function of its own).
"""

from __future__ import annotations

import numpy as np
import pytest

import itogen
from itogen.runtime.core.records import Record, simulate_record
from itogen.runtime.core.scenario import load_scenario
from itogen.runtime.estimation.estimate import estimate
from tests.helpers import workspace

EPS = np.finfo(float).eps
#: Full 2 × 2 gains (off-diagonals included) in acceleration units, joint 3 damped enough for
#: the discrete model (6.9) to be stable.
KP_FULL = np.array([[1.69, 0.2], [0.1, 0.6]])
KD_FULL = np.array([[0.3, 0.05], [0.0, 0.2]])


@pytest.fixture(scope="module")
def gen():
    """The Phantom's generated Functions (compiled; the VM without a compiler)."""
    return itogen.load("phantom_omni")


@pytest.fixture(scope="module")
def slave_step(gen):
    """The per-sample slave update (6.9), as serialized next to the generated C."""
    from itogen.runtime.core.loader import load_serialized

    return load_serialized(gen.folder, "slave_step", gen.manifest)


@pytest.fixture(scope="module")
def model(models):
    return models["phantom_omni"]


@pytest.fixture(scope="module")
def ch6():
    return load_scenario("ch6", kind="ch6")


# -- numpy references (thesis §6.3, §6.4) -----------------------------------------------------


def slave_update_np(model, qs0, qs1, qm0, qm1, tau2, W2, Kp, Kd, dt, sigma_e, theta):
    """q_s[n+2] of eq. (6.9) written out term by term, split into 2q_s[n+1] − q_s[n]
    and the increment (returned separately so it can be compared without cancellation)."""
    Ms, Mm = model.M(qs0, theta), model.M(qm0, theta)
    psi1 = -np.linalg.solve(Ms, model.N(qs0, (qs1 - qs0) / dt, theta))
    psi2 = np.linalg.inv(Ms)
    L = psi2 @ Mm
    dq0, dq1 = qs0 - qm0, qs1 - qm1
    increment = (dt**2 * psi1 - dt**2 * L @ (Kp @ dq0 + Kd @ (dq1 - dq0) / dt)
                 + psi2 @ (sigma_e * dt**1.5 * W2 + dt**2 * tau2))
    return 2 * qs1 - qs0, increment


def master_torque_np(model, qm0, qm1, qm2, dt, theta):
    """τ_mo[n+2] = M(q_m[n]) (q_m[n+2] − 2q_m[n+1] + q_m[n])/Δ²
    + N(q_m[n], (q_m[n+1] − q_m[n])/Δ)."""
    return (model.M(qm0, theta) @ (qm2 - 2 * qm1 + qm0) / dt**2
            + model.N(qm0, (qm1 - qm0) / dt, theta))


def regression_np(model, qs0, qs1, qs2, qm0, qm1, qm2, tau2, sigma_e, dt, theta):
    """ξ[n+2], X[n], Y[n] of eq. (6.26) as printed (sign of X fixed)."""
    n = len(qs0)
    Ms, Mm = model.M(qs0, theta), model.M(qm0, theta)
    psi1 = -np.linalg.solve(Ms, model.N(qs0, (qs1 - qs0) / dt, theta))
    psi2 = np.linalg.inv(Ms)
    L = psi2 @ Mm
    dq0, dq1 = qs0 - qm0, qs1 - qm1
    xi = qs2 - 2 * qs1 + qs0 - dt**2 * psi1 - dt**2 * psi2 @ tau2
    I = np.eye(n)
    X = -dt**2 * L @ np.hstack([np.kron(dq0[None, :], I), np.kron(((dq1 - dq0) / dt)[None, :], I)])
    Y = sigma_e * dt**1.5 * psi2
    return xi, X, Y


def kappa_of(Kp, Kd):
    return np.concatenate([np.ravel(Kp, order="F"), np.ravel(Kd, order="F")])


def random_inputs(model, rng):
    """A random sample: q's in the model's range, full gains, dt ∈ [1 ms, 20 ms]."""
    lo, hi = np.array(model.q_lower), np.array(model.q_upper)
    q = [rng.uniform(lo, hi) for _ in range(6)]
    return {"qs0": q[0], "qs1": q[0] + 0.05 * (q[1] - q[0]), "qs2": q[0] + 0.1 * (q[2] - q[0]),
            "qm0": q[3], "qm1": q[3] + 0.05 * (q[4] - q[3]), "qm2": q[3] + 0.1 * (q[5] - q[3]),
            "tau2": rng.normal(0, 0.2, model.n), "W2": rng.standard_normal(model.n),
            "Kp": rng.normal(1.0, 0.5, (model.n, model.n)),
            "Kd": rng.normal(0.3, 0.2, (model.n, model.n)),
            "dt": float(rng.uniform(1e-3, 2e-2)), "sigma_e": float(rng.uniform(1e-5, 1e-1))}


def master_and_torque(model, scenario, samples):
    """The scenario's master trajectory q_m (n × N) and τ_mo by the numpy inverse dynamics."""
    dt = scenario.data["dt"]
    theta = np.asarray(model.param_nominal, float)
    qm = scenario.reference(np.arange(samples) * dt, "master")[0][: model.n]
    tau = np.zeros((model.n, samples))
    for k in range(samples - 2):
        tau[:, k + 2] = master_torque_np(model, qm[:, k], qm[:, k + 1], qm[:, k + 2], dt, theta)
    return qm, tau


# -- the slave update (6.9) -------------------------------------------------------------------


def test_theta_of_generated_code_is_the_models(gen, model):
    np.testing.assert_array_equal(gen.theta_nominal, np.asarray(model.param_nominal, float))


def test_slave_step_equals_numpy_eq_6_9(gen, model, slave_step):
    """At random states, gains, noise and sample times the serialized slave step is (6.9)."""
    rng = np.random.default_rng(61)
    theta = gen.theta_nominal
    for _ in range(40):
        s = random_inputs(model, rng)
        base, increment = slave_update_np(model, s["qs0"], s["qs1"], s["qm0"], s["qm1"],
                                          s["tau2"], s["W2"], s["Kp"], s["Kd"], s["dt"],
                                          s["sigma_e"], theta)
        out = np.array(slave_step(np.concatenate([s["qs0"], s["qs1"]]), s["qm0"], s["qm1"],
                                  s["tau2"], s["W2"], s["Kp"], s["Kd"], s["dt"], s["sigma_e"],
                                  theta)).ravel()
        np.testing.assert_array_equal(out[:2], s["qs1"])       # the state shifts by one sample
        # Compare the increment: a relative 1e-12 of its terms plus the rounding of qs2 itself.
        err = np.max(np.abs((out[2:] - base) - increment))
        assert err <= 1e-12 * np.max(np.abs(increment)) + 8 * EPS * np.max(np.abs(out)), err


def test_master_torque_equals_inverse_dynamics(gen, model):
    """master_torque is the master's inverse dynamics discretised as (6.9)."""
    rng = np.random.default_rng(62)
    for _ in range(30):
        s = random_inputs(model, rng)
        expected = master_torque_np(model, s["qm0"], s["qm1"], s["qm2"], s["dt"],
                                    gen.theta_nominal)
        got = np.array(gen.master_torque(s["qm0"], s["qm1"], s["qm2"], s["dt"],
                                         gen.theta_nominal)).ravel()
        # Scale: the inertial term before its cancellation, M (q2 − 2q1 + q0)/Δ² ~ |q|/Δ² · |M|.
        scale = np.max(np.abs(s["qm2"])) / s["dt"] ** 2 * np.max(np.abs(model.M(s["qm0"])))
        assert np.max(np.abs(got - expected)) <= 1e-12 * scale


def test_slave_follows_master_exactly_without_noise(gen, ch6):
    """With W = 0 and τ_mo from ``master_torque``, q_s ≡ q_m solves (6.9): a slave started on
    the master stays on it for a whole chunk (10 s), to rounding. The same torque one sample
    late (the index shift of the thesis's (6.3)) leaves it millimetres off."""
    sim = gen.fast("slave_sim")
    chunk = sim.in_shapes[1][1]
    d, theta = ch6.data, gen.theta_nominal
    qm = ch6.reference(np.arange(chunk + 3) * d["dt"], "master")[0][: gen.n]
    torque = gen.fast("master_torque_map")
    (tau,) = torque(qm[:, :-3], qm[:, 1:-2], qm[:, 2:-1], d["dt"], theta)
    (tau_late,) = torque(qm[:, 1:-2], qm[:, 2:-1], qm[:, 3:], d["dt"], theta)
    Kp, Kd = (np.array(d["gains"][k]) for k in ("Kp", "Kd"))
    q0 = np.concatenate([qm[:, 0], qm[:, 1]])

    def deviation(tau, W, sigma):
        (out,) = sim(q0, qm[:, :-3], qm[:, 1:-2], tau, W, Kp, Kd, d["dt"], sigma, theta)
        return np.max(np.abs(out[gen.n:] - qm[:, 2:-1]))

    noise = np.random.default_rng(63).standard_normal((gen.n, chunk))
    # Rounding (ε|q| ≈ 1e-16 a step) kicks the nearly undamped joint-3 error oscillation
    # (ω ≈ 9 rad/s) by ε|q|/(Δω) ≈ 1e-14 a step; as a random walk over 1e4 steps ≈ 1e-12.
    for W, sigma in ((np.zeros_like(noise), d["sigma_e"]), (noise, 0.0)):
        assert deviation(tau, W, sigma) <= 1e-10
    assert deviation(tau_late, np.zeros_like(noise), d["sigma_e"]) > 1e-4


def test_slave_sim_equals_repeated_slave_step(gen, model, slave_step, ch6):
    """The compiled ``slave_sim`` (mapaccum) over one chunk equals the per-sample step
    iterated in the VM, and each of its steps equals the numpy (6.9)."""
    sim = gen.fast("slave_sim")
    chunk = sim.in_shapes[1][1]
    d, theta, n = ch6.data, gen.theta_nominal, gen.n
    qm, tau = master_and_torque(model, ch6, chunk + 2)
    W = np.random.default_rng(64).standard_normal((n, chunk))
    sigma = 1e-3
    state0 = np.concatenate([qm[:, 0] + 0.01, qm[:, 1] + 0.012])
    (out,) = sim(state0, qm[:, :-2], qm[:, 1:-1], tau[:, 2:], W, KP_FULL, KD_FULL, d["dt"],
                 sigma, theta)
    state, states = state0, []
    for k in range(chunk):
        state = np.array(slave_step(state, qm[:, k], qm[:, k + 1], tau[:, k + 2], W[:, k],
                                    KP_FULL, KD_FULL, d["dt"], sigma, theta)).ravel()
        states.append(state)
    states = np.array(states).T
    assert np.max(np.abs(out - states)) <= 1e-12 * np.max(np.abs(states))
    assert np.max(np.abs(out[n:] - qm[:, 2:])) > 1e-3        # the slave did leave the master
    for k in range(0, chunk, 499):
        prev = state0 if k == 0 else out[:, k - 1]
        base, inc = slave_update_np(model, prev[:n], prev[n:], qm[:, k], qm[:, k + 1],
                                    tau[:, k + 2], W[:, k], KP_FULL, KD_FULL, d["dt"], sigma,
                                    theta)
        err = np.max(np.abs(out[n:, k] - base - inc))
        assert err <= 1e-12 * np.max(np.abs(inc)) + 8 * EPS * np.max(np.abs(base)), (k, err)


# -- the regression (6.26) --------------------------------------------------------------------


def test_regression_terms_equal_printed_6_26(gen, model):
    """``regression_terms`` is (6.26) as printed (sign of X fixed) at random states."""
    rng = np.random.default_rng(65)
    for _ in range(30):
        s = random_inputs(model, rng)
        args = [s[k] for k in ("qs0", "qs1", "qs2", "qm0", "qm1", "qm2", "tau2")]
        expected = regression_np(model, *args, s["sigma_e"], s["dt"], gen.theta_nominal)
        got = [np.array(v) for v in gen.regression_terms(*args, s["sigma_e"], s["dt"],
                                                         gen.theta_nominal)]
        for name, g, e in zip(("xi", "X", "Y"), got, expected):
            e = np.reshape(e, g.shape)
            assert np.max(np.abs(g - e)) <= 1e-12 * np.max(np.abs(e)), name


def test_normal_equations_are_the_whitened_printed_regression(gen, model):
    """J₀, b₀, c₀ per sample = Y₀⁻¹X, Y₀⁻¹ξ of (6.26) with Y₀ = Y/σ_E, and the whitened
    residual = Y₀⁻¹(ξ − Xκ), Y inverted numerically."""
    rng = np.random.default_rng(66)
    theta = gen.theta_nominal
    for _ in range(30):
        s = random_inputs(model, rng)
        args = [s[k] for k in ("qs0", "qs1", "qs2", "qm0", "qm1", "qm2", "tau2")]
        xi, X, Y = (np.array(v) for v in gen.regression_terms(*args, s["sigma_e"], s["dt"],
                                                               theta))
        Xw = np.linalg.solve(Y, X) * s["sigma_e"]
        xw = np.linalg.solve(Y, xi).ravel() * s["sigma_e"]
        J0, b0, c0 = (np.array(v) for v in gen.normal_equations(*args, s["dt"], theta))
        assert np.max(np.abs(J0 - Xw.T @ Xw)) <= 1e-10 * np.max(np.abs(Xw.T @ Xw))
        assert np.max(np.abs(b0.ravel() - Xw.T @ xw)) <= 1e-10 * np.max(np.abs(Xw)) * np.max(
            np.abs(xw))
        assert abs(c0.item() - xw @ xw) <= 1e-10 * (xw @ xw)
        kappa = rng.normal(0, 1, 2 * model.n**2)
        r = np.array(gen.whitened_residual(*args, kappa, s["dt"], theta)).ravel()
        expected = xw - Xw @ kappa
        assert np.max(np.abs(r - expected)) <= 1e-10 * (np.max(np.abs(xw))
                                                        + np.max(np.abs(Xw @ kappa)))


def test_regression_identity_holds_exactly_on_simulated_data(gen, ch6):
    """ξ[n+2] = X[n] κ + Y[n] W[n+2] (6.27) per sample with the true κ and the W that drove
    the simulation: the regression is the simulation's model, not an approximation of it."""
    rec = simulate_record(gen, ch6, samples=3000, seed=5)
    kappa = kappa_of(rec.truth["Kp"], rec.truth["Kd"])
    qs, qm, tau, W = rec.qs, rec.qm, rec.tau, rec.truth["W"]
    m = rec.samples - 2
    fn = gen.regression_terms.map(m)
    xi, X, Y = (np.array(v) for v in fn(qs[:, :-2], qs[:, 1:-1], qs[:, 2:], qm[:, :-2],
                                        qm[:, 1:-1], qm[:, 2:], tau[:, 2:],
                                        rec.truth["sigma_e"], rec.dt, gen.theta_nominal))
    n = rec.n
    X = X.reshape(n, m, 2 * n * n).transpose(1, 0, 2)          # (m, n, 2n²)
    Y = Y.reshape(n, m, n).transpose(1, 0, 2)                  # (m, n, n)
    lhs = xi.T - X @ kappa                                     # (m, n)
    rhs = np.einsum("kij,jk->ki", Y, W[:, 2:])
    assert np.std(rhs) > 1e-8                                  # a real noise term
    # The only error is the rounding of q_s[n+2] (|q_s| ≲ 0.4 rad) in the simulation and of
    # the second difference here: a few ulps of |q_s|, ~1e-9 of the noise term.
    err = np.max(np.abs(lhs - rhs))
    assert err <= 64 * EPS * np.max(np.abs(qs)), err


# -- the linearised regression (6.13–6.24) ----------------------------------------------------


def _free_increment(model, q0, q1, tau, dt, theta):
    """Δ² M(q0)⁻¹(τ − N(q0, (q1 − q0)/Δ)) column-wise: the K = 0, W = 0 update of (6.9) minus
    its linear part 2q1 − q0, for n × K arrays (mapped model functions, batched solve)."""
    n, K = q0.shape
    ws = workspace(model)
    M = np.array(ws.function("M").map(K)(q0, theta)).reshape(n, K, n).transpose(1, 0, 2)
    N = np.array(ws.function("N").map(K)(q0, (q1 - q0) / dt, theta))
    return dt**2 * np.linalg.solve(M, (tau - N).T[..., None])[..., 0].T


def _free_jacobians(model, qm, tau, dt, theta, step=1e-6):
    """A[n] = ∂g/∂q_s[n+1], B[n] = ∂g/∂q_s[n] of the K = 0 update g at q_s = q_m (6.14), by
    central differences of the nonlinear part (exact in q_s[n+1]: N is quadratic in q̇)."""
    n, N = qm.shape
    q0, q1, t2 = qm[:, :-2], qm[:, 1:-1], tau[:, 2:]
    A = np.tile(2 * np.eye(n), (N - 2, 1, 1))
    B = np.tile(-np.eye(n), (N - 2, 1, 1))
    for j in range(n):
        e = np.zeros((n, 1))
        e[j] = step
        A[:, :, j] += ((_free_increment(model, q0, q1 + e, t2, dt, theta)
                        - _free_increment(model, q0, q1 - e, t2, dt, theta)) / (2 * step)).T
        B[:, :, j] += ((_free_increment(model, q0 + e, q1, t2, dt, theta)
                        - _free_increment(model, q0 - e, q1, t2, dt, theta)) / (2 * step)).T
    return A, B


def test_linearized_recovers_alpha_beta_on_linearised_data(gen, model, ch6):
    """On data that follow the linearised model (6.15) exactly,
    δq[n+2] = (A[n] − α) δq[n+1] + (B[n] − β) δq[n], the linearised normal equations give the
    true α = Δ Kd, β = Δ² Kp − Δ Kd, i.e. the true full gains, to the precision of the
    difference-quotient A, B used to build the data."""
    dt, theta, n = ch6.data["dt"], gen.theta_nominal, gen.n
    samples = 4000
    qm, tau = master_and_torque(model, ch6, samples)
    A, B = _free_jacobians(model, qm, tau, dt, theta)
    alpha, beta = dt * KD_FULL, dt**2 * KP_FULL - dt * KD_FULL
    dq = np.zeros((n, samples))
    dq[:, 0], dq[:, 1] = [0.02, -0.01], [0.021, -0.012]   # a transient: W = 0, no noise
    for k in range(samples - 2):
        dq[:, k + 2] = (A[k] - alpha) @ dq[:, k + 1] + (B[k] - beta) @ dq[:, k]
    assert np.max(np.abs(dq[:, -200:])) > 1e-3            # still excited at the end
    rec = Record(dt=dt, qm=qm, qs=qm + dq, tau=tau)
    est = estimate(gen, rec, method="linearized", sigma_e=1e-4)
    # Observed ≈ 1e-9: the ~5e-13 error of the difference-quotient A, B, amplified by the
    # conditioning of one noise-free transient.
    np.testing.assert_allclose(est.Kd, KD_FULL, rtol=0, atol=1e-8)
    np.testing.assert_allclose(est.Kp, KP_FULL, rtol=0, atol=1e-8)
    # A noise-free record has (numerically) zero residual in the linearised regression.
    assert est.extra["sigma_e_linearized"] <= 1e-8


def test_linearized_bias_is_first_order_in_delta_q(gen):
    """The linearised estimator's departure from the exact MLE ("ls") on the same record is
    O(δq): ten times the environment noise (δq × 10, in the linear regime of the
    Phantom's nearly undamped joint 3) gives ten times the difference, in CRLB units (the CRLB
    itself does not depend on σ_E)."""
    sizes = []
    for sigma in (1e-5, 1e-4):
        sc = load_scenario("ch6", kind="ch6")
        sc.data["sigma_e"] = sigma
        rec = simulate_record(gen, sc, seed=0)
        ls = estimate(gen, rec, method="ls")
        lin = estimate(gen, rec, method="linearized")
        sizes.append(np.linalg.norm((lin.kappa - ls.kappa) / np.sqrt(np.diag(ls.crlb))))
    ratio = sizes[1] / sizes[0]
    assert 5 <= ratio <= 20, (sizes, ratio)     # O(δq): 10; O(1) would be 1, O(δq²) 100
    assert sizes[1] < 0.5                       # at the default noise the bias is small


# -- the error model (6.43–6.44) ---------------------------------------------------------------


def test_slave_error_model_matches_finite_differences(gen, model, slave_step):
    """A, G of ``slave_error_model`` = the Jacobians of the slave step (6.9) in the error state
    δ = [δq; δq̇] at q_s = q_m, master at rest, by central differences.

    At rest τ_mo = N(q_m, 0) and the τ-variation Ψ₂₁ of (6.11), which (6.44) leaves out, vanishes
    for this model (∂M/∂q · M⁻¹G = 0: M depends on q3 only through m11 and G acts on q3 only)."""
    rng = np.random.default_rng(67)
    theta, n, dt = gen.theta_nominal, gen.n, 1e-3
    lo, hi = np.array(model.q_lower), np.array(model.q_upper)
    for _ in range(5):
        qm = rng.uniform(lo, hi)
        Kp, Kd = rng.normal(1.0, 0.5, (n, n)), rng.normal(0.3, 0.2, (n, n))
        tau = np.array(gen.master_torque(qm, qm, qm, dt, theta)).ravel()

        def step(delta, W, qm=qm, tau=tau, Kp=Kp, Kd=Kd):
            qs0 = qm + delta[:n]
            qs1 = qs0 + dt * delta[n:]
            out = np.array(slave_step(np.concatenate([qs0, qs1]), qm, qm, tau, W, Kp, Kd, dt,
                                      1.0, theta)).ravel()
            return np.concatenate([out[:n] - qm, (out[n:] - out[:n]) / dt])

        zero_w = np.zeros(n)
        h = np.array([1e-4] * n + [1e-2] * n)          # δq [rad], δq̇ [rad/s]
        A_fd = np.column_stack([(step(h[i] * e, zero_w) - step(-h[i] * e, zero_w)) / (2 * h[i])
                                for i, e in enumerate(np.eye(2 * n))])
        G_fd = np.column_stack([(step(np.zeros(2 * n), e) - step(np.zeros(2 * n), -e)) / 2
                                for e in np.eye(n)])
        A, G = (np.array(v) for v in gen.slave_error_model(qm, np.zeros(n), Kp, Kd, dt, 1.0,
                                                            theta))
        # Rounding of q_s (|q| ≤ 1.7) divided by Δ and the step: ≲ 1e-9.
        np.testing.assert_allclose(A_fd, A, rtol=0, atol=1e-8)
        np.testing.assert_allclose(G_fd, G, rtol=1e-9, atol=1e-9)
        sigma = 3e-4
        _, G_s = (np.array(v) for v in gen.slave_error_model(qm, np.zeros(n), Kp, Kd, dt, sigma,
                                                              theta))
        np.testing.assert_allclose(G_s, sigma * G, rtol=1e-14)
