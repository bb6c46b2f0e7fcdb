"""State observers: continuous–discrete EKF, the thesis's Kalman–Bucy form, low-pass baseline.

Every observer is split into ``correct`` (at the sample t_k, with the measurement z_k) and
``propagate`` (from t_k to t_{k+1} with the torque τ_k held), so that the control step can use
the corrected estimate at t_k. All Jacobians are exact (CasADi). A non-finite measurement is
ignored (prediction only) and reported in the status flag (SPEC §3).
"""

from __future__ import annotations

import casadi as ca

from symbolic import kernels, sde

#: Largest finite double; |z| below it is finite (NaN compares false), and CasADi does not
#: simplify the comparison away as it would ``z - z == 0``.
DBL_MAX = 1.7976931348623157e308


def all_finite(v):
    """1 when every entry of v is finite, else 0 (SX)."""
    flag = 1
    for k in range(v.numel()):
        flag = ca.logic_and(flag, ca.fabs(v[k]) <= DBL_MAX)
    return flag


measurement_is_finite = all_finite


def symmetric_product(A, B):
    """A Bᵀ for a product known to be symmetric (e.g. T = ΦP, B = Φ gives ΦPΦᵀ): only the
    upper triangle is computed and mirrored, so the result is symmetric exactly."""
    m = A.shape[0]
    out = ca.SX(m, m)
    for i in range(m):
        for j in range(i, m):
            out[i, j] = out[j, i] = ca.dot(A[i, :].T, B[j, :].T)
    return out


def rk4(f, y, h, *, k1=None):
    """One classical Runge–Kutta step of y' = f(y) over h (``k1`` = f(y) if known)."""
    k1 = f(y) if k1 is None else k1
    k2 = f(y + h / 2 * k1)
    k3 = f(y + h / 2 * k2)
    k4 = f(y + h * k3)
    return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def G_tilde(model, q, sigma_w, theta):
    """G̃ = [0; σ_w M(q)⁻¹] (2n × n), the noise map of the state (eq. 3.3)."""
    G = model.casadi_function("G")(q, sigma_w, theta)
    return ca.vertcat(ca.SX.zeros(model.n, model.n), G)


def measurement_matrix(n):
    """H = [I_n 0]: the encoders measure positions only."""
    return ca.horzcat(ca.SX.eye(n), ca.SX.zeros(n, n))


def _riccati_rhs(model, x_hat, P, tau, sigma_w, theta):
    """Ṗ = psi_jac P + P psi_jacᵀ + G̃ G̃ᵀ (eq. 3.6 without its measurement term)."""
    A = sde.drift_jacobian(model, x_hat, tau, theta)
    Gt = G_tilde(model, x_hat[: model.n], sigma_w, theta)
    return A @ P + P @ A.T + Gt @ Gt.T


def ekf_correct(model, z, x_hat, P, r_var):
    """Discrete update with H = [I 0], Joseph form (SPEC §3); skipped for non-finite z.

    .. math:: L = P H^T (H P H^T + R)^{-1},\\; P^+ = (I - LH) P (I - LH)^T + L R L^T

    Returns ``(x_post, P_post, skipped)``.
    """
    n = model.n
    H = measurement_matrix(n)
    R = r_var * ca.SX.eye(n)                    # R = r I: L R Lᵀ = r L Lᵀ below
    ok = measurement_is_finite(z)
    z_safe = ca.if_else(ok, z, H @ x_hat)
    S = H @ P @ H.T + R
    L = sde.spd_solve(S, H @ P).T              # P Hᵀ S⁻¹ with S ≻ 0, P symmetric
    I_LH = ca.SX.eye(2 * n) - L @ H
    P_joseph = symmetric_product(I_LH @ P, I_LH) + r_var * symmetric_product(L, L)
    x_post = ca.if_else(ok, x_hat + L @ (z_safe - H @ x_hat), x_hat)
    P_post = ca.if_else(ok, P_joseph, P)   # symmetric by construction: (P + Pᵀ)/2 is P
    return x_post, P_post, 1 - ok


#: How ekf_propagate forms Φ: "series" (default) or "exact" (issue 9, item 3).
PHI_FORMS = ("series", "exact")
#: ``ekf_propagate_exact`` is generated beside the default for models up to this many joints
#: (for comparison; its Φ costs four (2n)³ products); larger models generate it when they
#: select it (``RobotModel.ekf_phi = "exact"``).
EXACT_PHI_MAX_N = 3
#: Terms of the series exp(AΔ) ≈ Σ_{k ≤ order} (AΔ)^k / k!: its truncation (≈ ‖AΔ‖³/6) is
#: below the O(Δ²) by which A varies along the step (measured: order 2 and 3 and expm differ
#: from the exact Φ by the same 9.0e-4 with A at x̂⁺).
PHI_SERIES_ORDER = 2


def transition_series(A, dt, order=PHI_SERIES_ORDER):
    """Φ ≈ exp(AΔ) by its truncated series, in Horner form: I + AΔ(I + AΔ/2(I + AΔ/3 …))."""
    I = ca.SX.eye(A.shape[0])
    Phi = I
    for k in range(order, 0, -1):
        Phi = I + (dt / k) * (A @ Phi)
    return Phi


def ekf_propagate(model, x_post, P_post, tau, dt, sigma_w, theta, *, phi="series"):
    r"""Predict x̂ from t_k to t_{k+1} by one RK4 step, τ held (eqs. 3.4, 4.13), and P by the
    congruence with a transition matrix Φ:

    .. math:: P^- = \Phi P \Phi^T + \tfrac{\Delta}{2}(\Phi \tilde G \tilde G^T \Phi^T
              + \tilde G^+ \tilde G^{+T})

    ``phi="series"``: Φ = Σ_{k≤2} (AΔ)^k/k! with A = psi_jac at RK4's midpoint stage
    x̂⁺ + Δ/2 psi(x̂⁺) — one Jacobian per step (issue 9). A at the midpoint rather than at x̂⁺
    makes Φ 60× closer to the exact one (max entry error 1.6e-5 against 9.0e-4 at random
    Phantom states with ‖AΔ‖ ≤ 0.11); the series' own truncation is below both.
    ``phi="exact"``: Φ = ∂x_{k+1}/∂x_k of the RK4 step, by the chain rule
    through its four stages (four psi_jac calls; equal to AD through them).

    Departs from SPEC §3 (RK4 of Ṗ = AP + PAᵀ + G̃G̃ᵀ): that RK4 step is not a congruence and
    lets P go indefinite (−1.6e-5 relative seen without process noise); this form is PSD by
    construction for any Φ and agrees with it to O(Δ²).
    """
    n = model.n
    psi = model.casadi_function("psi")
    if phi == "series":
        k1 = psi(x_post, tau, theta)
        x_mid = x_post + dt / 2 * k1                    # RK4's second stage point
        x_next = rk4(lambda y: psi(y, tau, theta), x_post, dt, k1=k1)
        Phi = transition_series(sde.drift_jacobian(model, x_mid, tau, theta), dt)
    elif phi == "exact":
        x_next, Phi = _rk4_step_exact(model)(x_post, tau, dt, theta)
    else:
        raise ValueError(f"unknown Φ form {phi!r}; use one of {PHI_FORMS}")
    # Φ P Φᵀ + Δ/2 Φ G̃₀G̃₀ᵀ Φᵀ as one congruence of P + Δ/2 G̃₀G̃₀ᵀ (G̃ = [0; G]).
    G0 = model.casadi_function("G")(x_post[:n], sigma_w, theta)
    G1 = model.casadi_function("G")(x_next[:n], sigma_w, theta)
    noise0 = ca.diagcat(ca.SX.zeros(n, n), symmetric_product(G0, G0))
    noise1 = ca.diagcat(ca.SX.zeros(n, n), symmetric_product(G1, G1))
    P = symmetric_product(Phi @ (P_post + dt / 2 * noise0), Phi) + dt / 2 * noise1
    return x_next, P


@kernels.cached
def _rk4_step_exact(model):
    r"""``rk4_step(x, tau, dt, theta) -> (x_next, Phi)``: the RK4 step and its exact Jacobian
    by the chain rule through the stages (what AD computes, from four psi_jac calls):

    .. math:: \partial k_{i+1} = A(y_{i+1})(I + c_i h\,\partial k_i),\quad
              \Phi = I + \tfrac h6(\partial k_1 + 2\partial k_2 + 2\partial k_3
              + \partial k_4)
    """
    n2 = 2 * model.n
    x = ca.SX.sym("x", n2)
    tau, dt = ca.SX.sym("tau", model.n), ca.SX.sym("dt")
    theta = ca.SX.sym("theta", len(model.param_names))
    psi = model.casadi_function("psi")
    I = ca.SX.eye(n2)
    ks, dks, y, dy = [], [], x, I
    for c in (0.5, 0.5, 1.0, None):
        ks.append(psi(y, tau, theta))
        dks.append(sde.drift_jacobian(model, y, tau, theta) @ dy)
        if c is not None:
            y, dy = x + c * dt * ks[-1], I + c * dt * dks[-1]
    x_next = x + dt / 6 * (ks[0] + 2 * ks[1] + 2 * ks[2] + ks[3])
    Phi = I + dt / 6 * (dks[0] + 2 * dks[1] + 2 * dks[2] + dks[3])
    return kernels.function("rk4_step", [x, tau, dt, theta], [x_next, Phi],
                            ["x", "tau", "dt", "theta"], ["x_next", "Phi"])


#: RK4 substeps of the Kalman–Bucy observer per sample. The Riccati term −P Hᵀ S_v⁻¹ H P
#: contracts P at rate 2P/S_v = 2·P(0)/(R dt) = 2e4 /s under Test A; RK4 is stable for
#: rate·h < 2.78, so h = 0.1 ms (10 substeps; 5 diverge, checked) — one 1 ms step diverges.
KB_SUBSTEPS = 10


def kalman_bucy_propagate(model, z, x_hat, P, tau, dt, sigma_w, r_var, theta,
                          n_steps=KB_SUBSTEPS):
    """The thesis's continuous observer (eq. 4.14) over one sample by RK4 substeps, z held.

    .. math:: \\dot{\\hat x} = \\psi + P H^T S_v^{-1}(z - H\\hat x),\\;
              \\dot P = AP + PA^T + \\tilde G\\tilde G^T - P H^T S_v^{-1} H P,\\; S_v = R\\,dt

    A non-finite z drops the measurement terms. Returns ``(x_next, P_next, skipped)``.
    """
    n, n2 = model.n, 2 * model.n
    H = measurement_matrix(n)
    ok = measurement_is_finite(z)
    z_safe = ca.if_else(ok, z, H @ x_hat)
    gain = ok / (r_var * dt)                      # zero gain when the measurement is bad
    substep = _kalman_bucy_substep(model)
    y = ca.vertcat(x_hat, ca.vec(P))
    for _ in range(n_steps):
        y = substep(y, z_safe, tau, gain, sigma_w, theta, dt / n_steps)
    P_next = ca.reshape(y[n2:], n2, n2)
    return y[:n2], (P_next + P_next.T) / 2, 1 - ok


@kernels.cached
def _kalman_bucy_substep(model):
    """``kalman_bucy_substep(y, z, tau, gain, sigma_w, theta, h) -> y_next``: one RK4 substep
    of (4.14) over h [s]."""
    rhs = _kalman_bucy_rhs(model)
    args = [ca.SX.sym(rhs.name_in(i), rhs.sparsity_in(i)) for i in range(rhs.n_in())]
    h = ca.SX.sym("h")
    y_next = rk4(lambda v: rhs(v, *args[1:]), args[0], h)
    return kernels.function("kalman_bucy_substep", [*args, h], [y_next],
                            [*(rhs.name_in(i) for i in range(rhs.n_in())), "h"], ["y_next"])


@kernels.cached
def _kalman_bucy_rhs(model):
    """``kalman_bucy_rhs(y, z, tau, gain, sigma_w, theta)``: d/dt of y = [x̂; vec P] (4.14),
    with S_v⁻¹ = gain·I."""
    n, n2 = model.n, 2 * model.n
    y, z, tau = ca.SX.sym("y", n2 + n2 * n2), ca.SX.sym("z", n), ca.SX.sym("tau", n)
    gain, sigma_w = ca.SX.sym("gain"), ca.SX.sym("sigma_w")
    theta = ca.SX.sym("theta", len(model.param_names))
    H = measurement_matrix(n)
    x, Pm = y[:n2], ca.reshape(y[n2:], n2, n2)
    PHt = Pm @ H.T
    dx = model.casadi_function("psi")(x, tau, theta) + gain * PHt @ (z - H @ x)
    dP = _riccati_rhs(model, x, Pm, tau, sigma_w, theta) - gain * PHt @ PHt.T
    return kernels.function("kalman_bucy_rhs", [y, z, tau, gain, sigma_w, theta],
                            [ca.vertcat(dx, ca.vec(dP))],
                            ["y", "z", "tau", "gain", "sigma_w", "theta"], ["ydot"])


def lowpass_coefficients(dt, omega_c, zeta_c):
    """Tustin discretisation of ω_c² s / (s² + 2ζ_c ω_c s + ω_c²) (SPEC §3, workbook §4.4 (i)).

    Returns normalised ``(b0, b1, b2, a1, a2)`` of y_k = b0 u_k + b1 u_{k−1} + b2 u_{k−2}
    − a1 y_{k−1} − a2 y_{k−2}.
    """
    K = 2 / dt                                  # s = K (z − 1)/(z + 1)
    w2 = omega_c**2
    a0 = K**2 + 2 * zeta_c * omega_c * K + w2
    return (w2 * K / a0, 0, -w2 * K / a0, (2 * w2 - 2 * K**2) / a0,
            (K**2 - 2 * zeta_c * omega_c * K + w2) / a0)


def lowpass_correct(model, z, x_prev, aux, dt, omega_c, zeta_c):
    """Workbook estimate: raw position, low-pass-differentiated velocity (transposed DF-II).

    ``aux = [s1; s2]`` (2n) is the filter state; a non-finite z repeats the last position.
    Returns ``(x_post, aux_next, skipped)``.
    """
    n = model.n
    ok = measurement_is_finite(z)
    u = ca.if_else(ok, z, x_prev[:n])
    b0, b1, b2, a1, a2 = lowpass_coefficients(dt, omega_c, zeta_c)
    s1, s2 = aux[:n], aux[n:]
    v = b0 * u + s1
    s1_next = b1 * u - a1 * v + s2
    s2_next = b2 * u - a2 * v
    return ca.vertcat(u, v), ca.vertcat(s1_next, s2_next), 1 - ok


def lowpass_initial_state(q0, dt, omega_c, zeta_c):
    """Filter state at rest at position q0 (zero velocity output)."""
    _, b1, b2, _, _ = lowpass_coefficients(dt, omega_c, zeta_c)
    return ca.vertcat((b1 + b2) * q0, b2 * q0)


@kernels.cached
def ekf_correct_function(model) -> ca.Function:
    """``ekf_correct(z, x_hat, P, r_var) -> (x_post, P_post, skipped)`` (kernel)."""
    n, n2 = model.n, 2 * model.n
    z, x, P, r_var = ca.SX.sym("z", n), ca.SX.sym("x_hat", n2), ca.SX.sym("P", n2, n2), \
        ca.SX.sym("r_var")
    return kernels.function("ekf_correct", [z, x, P, r_var], list(ekf_correct(model, z, x, P,
                                                                               r_var)),
                            ["z", "x_hat", "P", "r_var"], ["x_post", "P_post", "skipped"])


def _propagate_symbols(model):
    n, n2 = model.n, 2 * model.n
    return (ca.SX.sym("x_post", n2), ca.SX.sym("P_post", n2, n2), ca.SX.sym("tau", n),
            ca.SX.sym("dt"), ca.SX.sym("sigma_w"), ca.SX.sym("theta", len(model.param_names)))


@kernels.cached
def ekf_propagate_function(model, phi="series") -> ca.Function:
    """``ekf_propagate[_exact](x_post, P_post, tau, dt, sigma_w, theta) -> (x_next, P_next)``
    (kernel; ``phi`` as in :func:`ekf_propagate`)."""
    args = _propagate_symbols(model)
    name = "ekf_propagate" + ("" if phi == "series" else "_exact")
    return kernels.function(name, list(args), list(ekf_propagate(model, *args, phi=phi)),
                            ["x_post", "P_post", "tau", "dt", "sigma_w", "theta"],
                            ["x_next", "P_next"])


@kernels.cached
def kalman_bucy_propagate_function(model) -> ca.Function:
    """``kalman_bucy_propagate(z, x_hat, P, tau, dt, sigma_w, r_var, theta)`` (kernel)."""
    n = model.n
    x, P, tau, dt, sigma_w, theta = _propagate_symbols(model)
    z, r_var = ca.SX.sym("z", n), ca.SX.sym("r_var")
    out = kalman_bucy_propagate(model, z, x, P, tau, dt, sigma_w, r_var, theta)
    return kernels.function("kalman_bucy_propagate", [z, x, P, tau, dt, sigma_w, r_var, theta],
                            list(out), ["z", "x_hat", "P", "tau", "dt", "sigma_w", "r_var",
                                        "theta"], ["x_next", "P_next", "skipped"])


@kernels.cached
def lowpass_correct_function(model) -> ca.Function:
    """``lowpass_correct(z, x_prev, aux, dt, omega_c, zeta_c) -> (x_post, aux_next, skipped)``."""
    n, n2 = model.n, 2 * model.n
    z, x, aux = ca.SX.sym("z", n), ca.SX.sym("x_prev", n2), ca.SX.sym("aux", n2)
    dt, omega_c, zeta_c = ca.SX.sym("dt"), ca.SX.sym("omega_c"), ca.SX.sym("zeta_c")
    return kernels.function("lowpass_correct", [z, x, aux, dt, omega_c, zeta_c],
                            list(lowpass_correct(model, z, x, aux, dt, omega_c, zeta_c)),
                            ["z", "x_prev", "aux", "dt", "omega_c", "zeta_c"],
                            ["x_post", "aux_next", "skipped"])


def observer_functions(model) -> list[ca.Function]:
    """The observer pieces as named Functions (θ last), for tests and users."""
    n = model.n
    q0, dt = ca.SX.sym("q0", n), ca.SX.sym("dt")
    omega_c, zeta_c = ca.SX.sym("omega_c"), ca.SX.sym("zeta_c")
    functions = [
        ekf_correct_function(model), ekf_propagate_function(model),
        lowpass_correct_function(model),
        ca.Function("lowpass_init", [q0, dt, omega_c, zeta_c],
                    [lowpass_initial_state(q0, dt, omega_c, zeta_c)],
                    ["q0", "dt", "omega_c", "zeta_c"], ["aux"]),
    ]
    if "kalman-bucy" in model.observers:
        functions.append(kalman_bucy_propagate_function(model))
    if model.n <= EXACT_PHI_MAX_N or model.ekf_phi == "exact":
        functions.append(ekf_propagate_function(model, "exact"))
    return functions
