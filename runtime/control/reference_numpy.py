"""Plain-numpy Phantom Omni closed loop (eqs. 3.1, 3.30, 3.32, 4.2–4.8), every formula
derived by hand.

An independent twin of the generated ``control_step_lyapunov`` and of the plant's Euler–Maruyama
sample: no CasADi and nothing from ``symbolic/``. The tests compare it with the generated code;
:func:`python_loop_run` is the benchmark's "Python loop" baseline (one compiled control step
and one numpy plant step per sample, where ``closed_loop_sim`` runs the whole loop in C).
"""

from __future__ import annotations

import math

import numpy as np

#: Names and sizes of the packed ``ctrl`` input (the manifest's ``layouts.ctrl`` for n = 2).
CTRL_LAYOUT = (("dt", 1), ("sigma_w", 4), ("r_var", 1), ("E", 1), ("omega0", 1), ("zeta0", 1),
               ("tau_max", 2), ("eps_gain", 1), ("wb_kp", 2), ("wb_kd", 2), ("lp_omega_c", 1),
               ("lp_zeta_c", 1), ("Q_t", 16), ("sigma_a", 1))
#: Status bits of a control step (the manifest's ``layouts.status_bits``).
SKIPPED, GUARDED, SATURATED, NONFINITE = 1, 2, 4, 8
N = 2  # joints q = [q1, q3]


def _m11(q3, a):
    """m11(q3) [kg·m²], its first two derivatives in q3 (eq. 4.4, corrected to match 4.6–4.7),
    and sin q3, cos q3. Scalar libm calls (``math``), as the generated C makes."""
    s, c, s2, c2 = math.sin(q3), math.cos(q3), math.sin(2 * q3), math.cos(2 * q3)
    m = a[0] + a[1] * c2 + a[2] * s2 + a[3] * s + a[4] * c
    dm = -2 * a[1] * s2 + 2 * a[2] * c2 + a[3] * c - a[4] * s
    ddm = -4 * a[1] * c2 - 4 * a[2] * s2 - a[3] * s - a[4] * c
    return m, dm, ddm, s, c


def _N(qd1, qd3, dm, s, c, a):
    """N1, N3 [N·m] (eqs. 4.6–4.7) from m11' and sin q3, cos q3."""
    return dm * qd1 * qd3, -0.5 * dm * qd1**2 + a[6] * s + a[7] * c


def phantom_M(q, theta):
    """Inertia matrix [kg·m²] of q = [q1, q3] (eq. 4.2).

    .. math:: M = \\mathrm{diag}(m_{11}(q_3), \\alpha_6)
    """
    return np.diag([_m11(q[1], theta)[0], theta[5]])


def phantom_N(q, qdot, theta):
    """Coriolis, centrifugal and gravity torque [N·m] (eqs. 4.6–4.7), from T and V by hand:
    ∂T/∂q1 = 0, (Ṁ q̇)_1 = m11' q̇3 q̇1, ∂T/∂q3 = ½ m11' q̇1², ∂V/∂q3 = α7 sin q3 + α8 cos q3.

    .. math:: N_1 = m_{11}' \\dot q_1 \\dot q_3,\\;
              N_3 = -\\tfrac12 m_{11}' \\dot q_1^2 + \\alpha_7 \\sin q_3 + \\alpha_8 \\cos q_3
    """
    _, dm, _, s, c = _m11(q[1], theta)
    return np.array(_N(qdot[0], qdot[1], dm, s, c, theta))


def phantom_psi(x, tau, theta):
    """Drift of x = [q1, q3, q̇1, q̇3] [rad/s, rad/s²] under torque τ [N·m] (eq. 3.3).

    .. math:: \\psi = [\\dot q;\\ M^{-1}(\\tau - N)]
    """
    m, dm, _, s, c = _m11(x[1], theta)
    N1, N3 = _N(x[2], x[3], dm, s, c, theta)
    return np.array([x[2], x[3], (tau[0] - N1) / m, (tau[1] - N3) / theta[5]])


def phantom_psi_jac(x, tau, theta):
    """∂psi/∂x (eq. 3.7), differentiated by hand: F1 = (τ1 − N1)/m11, F3 = (τ3 − N3)/α6.

    .. math:: \\partial F_1/\\partial q_3 = -(m_{11}'' \\dot q_1 \\dot q_3 + m_{11}' F_1)/m_{11},
              \\; \\partial F_3/\\partial q_3 = (\\tfrac12 m_{11}'' \\dot q_1^2
              - \\alpha_7 \\cos q_3 + \\alpha_8 \\sin q_3)/\\alpha_6
    """
    a = theta
    qd1, qd3 = x[2], x[3]
    m, dm, ddm, s, c = _m11(x[1], a)
    F1 = (tau[0] - dm * qd1 * qd3) / m
    return np.array([
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [0.0, -(ddm * qd1 * qd3 + dm * F1) / m, -dm * qd3 / m, -dm * qd1 / m],
        [0.0, (0.5 * ddm * qd1**2 - a[6] * c + a[7] * s) / a[5], dm * qd1 / a[5], 0.0]])


def _noise_factor(sigma_w) -> np.ndarray:
    """Σ_w (2 × 2) from σ_w as a scenario gives it: one number (× I), a diagonal, the matrix."""
    s = np.asarray(sigma_w, float)
    return s * np.eye(N) if s.ndim == 0 else (np.diag(s) if s.ndim == 1 else s)


def _G_tilde(q, sigma_w, theta, sigma_a=0.0):
    """G̃ = [0; M(q)⁻¹ Σ_w + σ_a I] (4 × 2), the state's noise map (eq. 3.3); M is diagonal."""
    inv_m = np.array([1 / _m11(q[1], theta)[0], 1 / theta[5]])
    G = inv_m[:, None] * _noise_factor(sigma_w) + sigma_a * np.eye(N)
    return np.vstack([np.zeros((N, N)), G])


def unpack_ctrl(ctrl):
    """Split the packed ``ctrl`` by :data:`CTRL_LAYOUT`: scalars as floats, Q_t as 4 × 4."""
    out, k = {}, 0
    for name, size in CTRL_LAYOUT:
        out[name] = float(ctrl[k]) if size == 1 else np.asarray(ctrl[k:k + size], float)
        k += size
    out["Q_t"] = out["Q_t"].reshape(2 * N, 2 * N, order="F")
    out["sigma_w"] = out["sigma_w"].reshape(N, N, order="F")
    return out


def ekf_correct(z, x_hat, P, r_var):
    """Joseph-form update with H = [I 0], R = r_var I; skipped when z is not finite.

    .. math:: L = P H^T (H P H^T + R)^{-1},\\; P^+ = (I - LH) P (I - LH)^T + L R L^T
    """
    if not np.all(np.isfinite(z)):
        return x_hat.copy(), P.copy(), 1
    L = np.linalg.solve(P[:N, :N] + r_var * np.eye(N), P[:N, :]).T   # P Hᵀ S⁻¹, S symmetric
    I_LH = np.eye(2 * N)
    I_LH[:, :N] -= L
    P_post = I_LH @ P @ I_LH.T + r_var * (L @ L.T)
    return x_hat + L @ (z - x_hat[:N]), (P_post + P_post.T) / 2, 0


def lyapunov_gain(x_post, x_d, K_prev, p):
    """[Kp Kd] = lower rows of K̃ (eq. 3.30 with W = S), or K_prev when guarded.

    .. math:: \\tilde K = \\sqrt{E}\\,\\Pi S f f^T Q_t^{-1} /
              \\sqrt{(f^T Q_t^{-1} f)(f^T S \\Pi S f)}, \\quad f = x_d - \\hat x
    """
    a_, b_ = p["omega0"] ** 2, 2 * p["zeta0"] * p["omega0"]
    s12 = 1 / (2 * a_)                       # A0ᵀ S + S A0 = −I, S block-scalar
    s22 = (1 + 1 / a_) / (2 * b_)
    f = x_d - x_post
    Qinv_f = np.linalg.solve(p["Q_t"], f)
    a = f @ Qinv_f
    PiSf = s12 * f[:N] + s22 * f[N:]         # the lower half of Π S f; its upper half is 0
    b = PiSf @ PiSf
    if not (a >= p["eps_gain"] and b >= p["eps_gain"]):
        return K_prev.copy(), 1
    return np.sqrt(p["E"]) / np.sqrt(a * b) * np.outer(PiSf, Qinv_f), 0    # Eq. (3.30)


def ctc_torque(x_post, x_d, qddot_d, K, theta):
    """Computed torque [N·m], unsaturated, K = [Kp Kd] on f = x_d − x̂ (eq. 3.32).

    .. math:: \\tau = M(\\hat q)(\\ddot q_d + K f) + N(\\hat q, \\hat{\\dot q})
    """
    return (phantom_M(x_post[:N], theta) @ (qddot_d + K @ (x_d - x_post))
            + phantom_N(x_post[:N], x_post[N:], theta))


def rk4_step(x, tau, dt, theta):
    """One RK4 step of x' = psi(x, τ) and its exact Jacobian Φ, by the chain rule per stage.

    .. math:: \\partial k_{i+1}/\\partial x = A(y_{i+1})(I + c_i h\\, \\partial k_i/\\partial x),
              \\; \\Phi = I + \\tfrac h6 (\\partial k_1 + 2\\partial k_2 + 2\\partial k_3
              + \\partial k_4)
    """
    I = np.eye(2 * N)
    ks, dks = [], []
    y, dy = x, I
    for c in (0.5, 0.5, 1.0, None):
        ks.append(phantom_psi(y, tau, theta))
        dks.append(phantom_psi_jac(y, tau, theta) @ dy)
        if c is not None:
            y, dy = x + c * dt * ks[-1], I + c * dt * dks[-1]
    x_next = x + dt / 6 * (ks[0] + 2 * ks[1] + 2 * ks[2] + ks[3])
    return x_next, I + dt / 6 * (dks[0] + 2 * dks[1] + 2 * dks[2] + dks[3])


def transition_series(A, dt, order=2):
    """Φ ≈ Σ_{k ≤ order} (AΔ)^k / k! (symbolic/stochastic/observers/cd_ekf.py's RK4 form)."""
    Phi = np.eye(A.shape[0])
    for k in range(order, 0, -1):
        Phi = np.eye(A.shape[0]) + (dt / k) * (A @ Phi)
    return Phi


#: γ of the L-stable Rosenbrock method ROS2 (Verwer, Spee, Blom & Hundsdorfer 1999).
ROS2_GAMMA = 1 + 1 / math.sqrt(2)


def rosenbrock_step(x, tau, dt, theta):
    """One ROS2 step of x' = psi(x, τ) with W = I − γΔ psi_jac(x), and Φ = R(Δ psi_jac), R its
    stability function (R(z) = (1 + (1 − 2γ)z)/(1 − γz)²): solved with numpy's dense solve.

    .. math:: k_1 = W^{-1}\\psi(x),\\; k_2 = W^{-1}(\\psi(x + \\Delta k_1) - 2k_1),\\;
              x^+ = x + \\tfrac32\\Delta k_1 + \\tfrac12\\Delta k_2
    """
    J = phantom_psi_jac(x, tau, theta)
    W = np.eye(2 * N) - ROS2_GAMMA * dt * J
    k1 = np.linalg.solve(W, phantom_psi(x, tau, theta))
    k2 = np.linalg.solve(W, phantom_psi(x + dt * k1, tau, theta) - 2 * k1)
    x_next = x + 1.5 * dt * k1 + 0.5 * dt * k2
    Phi = np.linalg.solve(W, np.linalg.solve(W, np.eye(2 * N) + (1 - 2 * ROS2_GAMMA) * dt * J))
    return x_next, Phi


def ekf_propagate(x_post, P_post, tau, dt, sigma_w, theta, scheme="rosenbrock", sigma_a=0.0):
    """Predict to t_{k+1}, τ held, and P through a transition Φ: one ROS2 step and its
    stability function (default, as the generated code), or RK4 (eqs. 3.4, 4.13) with the
    series from psi_jac at RK4's midpoint stage (``"rk4"``) or the RK4 step's exact Jacobian
    (``"rk4-exact"``).

    Departs from RK4 of the Riccati ODE as symbolic/stochastic/observers/cd_ekf.py does
    (docs/control.md, "Where itogen departs from its specification"): this form is positive
    semidefinite by construction and agrees with it to O(Δ²).

    .. math:: P^- = \\Phi P \\Phi^T + \\tfrac{\\Delta}{2}(\\Phi \\tilde G_0 \\tilde G_0^T
              \\Phi^T + \\tilde G_1 \\tilde G_1^T)
    """
    if scheme == "rosenbrock":
        x_next, Phi = rosenbrock_step(x_post, tau, dt, theta)
    elif scheme == "rk4":   # A at RK4's midpoint stage, as symbolic/stochastic/observers/cd_ekf.py
        k1 = phantom_psi(x_post, tau, theta)
        k2 = phantom_psi(x_post + dt / 2 * k1, tau, theta)
        k3 = phantom_psi(x_post + dt / 2 * k2, tau, theta)
        k4 = phantom_psi(x_post + dt * k3, tau, theta)
        x_next = x_post + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        Phi = transition_series(phantom_psi_jac(x_post + dt / 2 * k1, tau, theta), dt)
    else:
        x_next, Phi = rk4_step(x_post, tau, dt, theta)
    PhiG0 = Phi @ _G_tilde(x_post[:N], sigma_w, theta, sigma_a)
    G1 = _G_tilde(x_next[:N], sigma_w, theta, sigma_a)
    P = Phi @ P_post @ Phi.T + dt / 2 * (PhiG0 @ PhiG0.T + G1 @ G1.T)
    return x_next, (P + P.T) / 2


def control_step_lyapunov(z, x_hat, P, aux, x_d, qddot_d, tau_prev, K_prev, ctrl, theta):
    """One sample of the lyapunov law with the CD-EKF, as the generated function:
    correct, gain, CTC torque, non-finite guard, saturation at ±τ_max, propagate.

    Returns ``(x_post, x_next, P_next, aux_next, tau, Kp, Kd, status)``; ``tau_prev`` is unused
    by this law, as in the generated step; status is a float of the bits 1, 2, 4, 8.
    """
    p = unpack_ctrl(ctrl)
    x_hat, P, x_d = (np.asarray(v, float) for v in (x_hat, P, x_d))
    theta = np.asarray(theta, float).tolist()   # Python floats: scalar arithmetic 3× faster
    x_post, P_post, skipped = ekf_correct(np.asarray(z, float), x_hat, P, p["r_var"])
    K, guarded = lyapunov_gain(x_post, x_d, np.asarray(K_prev, float), p)
    tau_raw = ctc_torque(x_post, x_d, np.asarray(qddot_d, float), K, theta)
    tau_ok = bool(np.all(np.isfinite(tau_raw)))
    # A non-finite torque is sent as zero, not clipped to ±τ_max (symbolic/control/control_step.py).
    tau_in = tau_raw if tau_ok else np.zeros(N)
    saturated = int(np.any(np.abs(tau_in) > p["tau_max"]))
    tau = np.clip(tau_in, -p["tau_max"], p["tau_max"])
    x_next, P_next = ekf_propagate(x_post, P_post, tau, p["dt"], p["sigma_w"], theta,
                                   sigma_a=p["sigma_a"])
    nonfinite = int(not (tau_ok and np.all(np.isfinite(x_next)) and np.all(np.isfinite(P_next))))
    status = float(SKIPPED * skipped + GUARDED * guarded + SATURATED * saturated
                   + NONFINITE * nonfinite)
    return (x_post, x_next, P_next, np.array(aux, float), tau, K[:, :N], K[:, N:], status)


def plant_step(x, tau, w, dt, sigma_w, theta, n_sub=10):
    """Euler–Maruyama over one sample, τ held, w (n × n_sub) standard normal (eq. 3.1).

    .. math:: x \\leftarrow x + h\\,\\psi(x, \\tau) + \\tilde G(q) \\sqrt h\\, \\xi_j,
              \\quad h = \\Delta / n_{sub}
    """
    h, sqrt_h = dt / n_sub, math.sqrt(dt / n_sub)
    x, theta = np.asarray(x, float), np.asarray(theta, float).tolist()
    for j in range(n_sub):
        # G̃(q) √h ξ = [0; M(q)⁻¹ Σ_w √h ξ] at the substep's start; M is diagonal. The
        # Phantom has no friction: the generated drift-implicit substep is this explicit one.
        noise = (_noise_factor(sigma_w) @ (sqrt_h * w[:, j])) / np.array(
            [_m11(x[1], theta)[0], theta[5]])
        x = x + h * phantom_psi(x, tau, theta)
        x[N:] += noise
    return x


def python_loop_run(gen, scenario, law="lyapunov", seed=0, samples=None):
    """The "Python loop" baseline: per sample z = q + σ_v v, the COMPILED control step
    (``gen.fast``), then :func:`plant_step` in numpy.

    Reference and noise are drawn exactly as :func:`runtime.control.simulate.run_seed` draws
    them for the scenario's horizon, so the first ``samples`` (default all) samples are that run's.
    Returns the per-sample ``x``, ``x_post`` (2n × K), ``tau`` (n × K), ``Kp``, ``Kd``
    (n² × K, column-major) and ``status`` (K), nominal θ for plant and controller.
    """
    # Imported here: the reference functions above need numpy only.
    from itogen.runtime.control.simulate import initial_state, loop_suffix

    n, lay, d = gen.n, gen.manifest["layouts"], scenario.data
    if gen.name != "phantom_omni":
        raise ValueError(f"the numpy plant is the Phantom Omni's, not {gen.name!r}")
    step = gen.fast(f"control_step_{loop_suffix(gen, law, d['observer'])}")
    chunk, n_sub, K = lay["chunk"], lay["n_sub"], scenario.n_samples
    samples = K if samples is None else int(samples)
    if not 1 <= samples <= K:
        raise ValueError(f"samples must be in 1…{K} (the scenario's horizon), got {samples}")
    t = np.arange(-(-K // chunk) * chunk) * d["dt"]
    x_d, qddot_d = scenario.reference(t)
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((n, t.size))
    w = rng.standard_normal((n * n_sub, t.size))
    ctrl, theta = scenario.ctrl_vector(lay["ctrl"], n), gen.theta_nominal
    s0, k, st = initial_state(gen, scenario, x_d[:, 0]), 0, {}
    for name, size in lay["loop_state"]:
        st[name] = s0[k:k + size]
        k += size
    x, x_hat, P, aux = st["x"], st["x_hat"], st["P"].reshape(2 * n, 2 * n, order="F"), st["aux"]
    tau, Kmat = st["tau_prev"], st["K_prev"].reshape(n, 2 * n, order="F")
    out = {"x": np.empty((2 * n, samples)), "x_post": np.empty((2 * n, samples)),
           "tau": np.empty((n, samples)), "Kp": np.empty((n * n, samples)),
           "Kd": np.empty((n * n, samples)), "status": np.empty(samples)}
    sd = np.sqrt(d["r_var"])
    for j in range(samples):
        z = x[:n] + sd * v[:, j]
        o = step(z=z, x_hat=x_hat, P=P, aux=aux, x_d=x_d[:, j], qddot_d=qddot_d[:, j],
                 tau_prev=tau, K_prev=Kmat, ctrl=ctrl, theta=theta)
        x_post, x_hat, P, aux, tau, Kp, Kd, status = (
            o[k] for k in ("x_post", "x_next", "P_next", "aux_next", "tau", "Kp", "Kd", "status"))
        Kmat = np.hstack([Kp, Kd])
        out["x"][:, j], out["x_post"][:, j], out["tau"][:, j] = x, x_post, tau
        out["Kp"][:, j], out["Kd"][:, j] = Kp.ravel(order="F"), Kd.ravel(order="F")
        out["status"][j] = status[0]
        x = plant_step(x, tau, w[:, j].reshape(n, n_sub, order="F"), d["dt"], d["sigma_w"],
                       theta, n_sub)
    return out
