"""The continuous–discrete EKF (eqs. 3.4–3.10, 4.13–4.18): a Joseph-form update at t_k and a
prediction to t_{k+1} — by default one L-stable Rosenbrock (ROS2) step, or the thesis's RK4 —
with a congruence for P."""

from __future__ import annotations

import math

import casadi as ca

from itogen.symbolic.dynamics import linalg
from itogen.symbolic.kernels import JOINT_MATRIX, JOINTS, SCALAR, STATE, STATE_MATRIX, THETA, kernel
from itogen.symbolic.stochastic import sde
from itogen.symbolic.stochastic.observers.common import (
    measurement_is_finite,
    measurement_matrix,
    rk4,
)
from itogen.symbolic.stochastic.observers.common import symmetric_product as sym_product

#: How the EKF may predict (:func:`ekf_propagate`'s ``scheme``; ``GenerateOptions.ekf_scheme``),
#: the first the default, each as the report and the docs describe it.
EKF_SCHEME_DESCRIPTIONS = {
    "rosenbrock": "one L-stable Rosenbrock (ROS2) step, Φ its stability matrix",
    "rk4": "the thesis's RK4 step (§4.5), Φ by a series in psi_jac",
    "rk4-exact": "the thesis's RK4 step (§4.5), Φ its exact Jacobian",
}
EKF_SCHEMES = tuple(EKF_SCHEME_DESCRIPTIONS)

#: ``ekf_propagate_rk4`` (the thesis's RK4 prediction) is generated beside the default for
#: models up to this many joints, for comparison.
RK4_VARIANT_MAX_N = 3
#: Terms of the series exp(AΔ) ≈ Σ_{k ≤ order} (AΔ)^k / k!: its truncation (≈ ‖AΔ‖³/6) is
#: below the O(Δ²) by which A varies along the step (measured: order 2 and 3 and expm differ
#: from the exact Φ by the same 9.0e-4 with A at x̂⁺).
PHI_SERIES_ORDER = 2


def kalman_gain(P, H, r_var):
    """The update's gain L = P Hᵀ (H P Hᵀ + R)⁻¹ with R = r I, by LDLᵀ (S ≻ 0, P
    symmetric)."""
    S = H @ P @ H.T + r_var * ca.SX.eye(H.shape[0])
    return linalg.spd_solve(S, H @ P).T


def joseph_update(z, x_hat, P, H, r_var):
    """Discrete update with a linear measurement z = H x + v, R = r I, in Joseph form;
    skipped for non-finite z.

    .. math:: L = P H^T (H P H^T + R)^{-1},\\; P^+ = (I - LH) P (I - LH)^T + L R L^T

    Returns ``(x_post, P_post, skipped)``.
    """
    ok = measurement_is_finite(z)
    z_safe = ca.if_else(ok, z, H @ x_hat)
    L = kalman_gain(P, H, r_var)
    I_LH = ca.SX.eye(x_hat.shape[0]) - L @ H
    P_joseph = sym_product(I_LH @ P, I_LH) + r_var * sym_product(L, L)
    x_post = ca.if_else(ok, x_hat + L @ (z_safe - H @ x_hat), x_hat)
    P_post = ca.if_else(ok, P_joseph, P)   # symmetric by construction: (P + Pᵀ)/2 is P
    return x_post, P_post, 1 - ok


@kernel("x_post", "P_post", "skipped")
def ekf_correct(ws, z: JOINTS, x_hat: STATE, P: STATE_MATRIX, r_var: SCALAR):
    """The update with the encoders' H = [I 0] (:func:`joseph_update`)."""
    return joseph_update(z, x_hat, P, measurement_matrix(ws.n), r_var)


def transition_series(A, dt, order=PHI_SERIES_ORDER):
    """Φ ≈ exp(AΔ) by its truncated series, in Horner form: I + AΔ(I + AΔ/2(I + AΔ/3 …))."""
    I = ca.SX.eye(A.shape[0])
    Phi = I
    for k in range(order, 0, -1):
        Phi = I + (dt / k) * (A @ Phi)
    return Phi


#: γ of the two-stage Rosenbrock method ROS2 (Verwer, Spee, Blom & Hundsdorfer 1999): second
#: order, and L-stable because γ² − 2γ + ½ = 0 removes the z² term of its stability function.
ROS2_GAMMA = 1 + 1 / math.sqrt(2)


def rosenbrock_step(ws, x, tau, dt, theta):
    r"""One ROS2 step of x' = psi(x, τ) over Δ with the exact Jacobian J = psi_jac(x), and its
    transition matrix Φ = R(ΔJ), R the method's stability function:

    .. math:: W = I - \gamma\Delta J,\; k_1 = W^{-1}\psi(x),\;
              k_2 = W^{-1}(\psi(x + \Delta k_1) - 2k_1),\;
              x^+ = x + \tfrac32\Delta k_1 + \tfrac12\Delta k_2,\;
              \Phi = W^{-2}(I + (1 - 2\gamma)\Delta J)

    L-stable: a damped joint with M⁻¹D Δ ≫ 1 decays in one step instead of exploding (RK4 is
    stable only for |λΔ| < 2.79). W is solved through its Schur complement on the velocity rows,
    B = M(I − γΔF_v − γ²Δ²F_q) = M + γΔ ∂ID/∂q̇ + γ²Δ² ∂ID/∂q (n × n, near SPD: LU without
    pivoting), with J = [[0, I], [F_q, F_v]].
    """
    J, solve_W, _ = _ros2_solver(ws, x, tau, dt, theta)
    psi = ws.function("psi")
    k1 = solve_W(psi(x, tau, theta))
    k2 = solve_W(psi(x + dt * k1, tau, theta) - 2 * k1)
    x_next = x + 1.5 * dt * k1 + 0.5 * dt * k2
    return x_next, _ros2_transition(J, solve_W, dt)


def _ros2_solver(ws, x, tau, dt, theta):
    """J = psi_jac(x, τ), b ↦ W⁻¹b for W = I − γΔJ (by its Schur complement on the velocity
    rows, see :func:`rosenbrock_step`), and W⁻¹∂psi/∂τ = W⁻¹[0; M⁻¹] = [γΔY; Y] with
    Y = B⁻¹ (the M of b = [0; M⁻¹] cancels)."""
    n, g = ws.n, ROS2_GAMMA * dt
    J = sde.drift_jacobian(ws, x, tau, theta)
    Fq, Fv = J[n:, :n], J[n:, n:]
    M = ws.function("M")(x[:n], theta)
    factors = linalg.lu_factor(M - g * (M @ Fv) - g ** 2 * (M @ Fq))

    def solve_W(b):
        y2 = linalg.lu_solve(factors, M @ (b[n:, :] + g * (Fq @ b[:n, :])))
        return ca.vertcat(b[:n, :] + g * y2, y2)

    def solve_W_torque():
        Y = linalg.lu_solve(factors, ca.SX.eye(n))
        return ca.vertcat(g * Y, Y)

    return J, solve_W, solve_W_torque


def _ros2_transition(J, solve_W, dt):
    """Φ = R(ΔJ) = W⁻²(I + (1 − 2γ)ΔJ), the ROS2 stability function at J."""
    return solve_W(solve_W(ca.SX.eye(J.shape[0]) + (1 - 2 * ROS2_GAMMA) * dt * J))


def rosenbrock_sensitivity(ws, x, tau, dt, theta):
    r"""∂x⁺/∂x and ∂x⁺/∂τ of the ROS2 step (:func:`rosenbrock_step`) with psi_jac held at
    (x, τ): the derivatives of the step of the linearised drift, exact for a linear one, and
    differing from the step's own by the O(Δ²) terms of ∂J/∂x (the second derivatives of psi,
    whose adjoint would need the third):

    .. math:: \Phi = R(\Delta J),\quad \partial k_1 = W^{-1}B,\quad
              \partial k_2 = W^{-1}(\Delta J\,\partial k_1 - 2\,\partial k_1) + \partial k_1,
              \quad \Gamma_\tau = \Delta(\tfrac32\partial k_1 + \tfrac12\partial k_2)

    with B = ∂psi/∂τ = [0; M⁻¹]."""
    J, solve_W, solve_W_torque = _ros2_solver(ws, x, tau, dt, theta)
    dk1 = solve_W_torque()
    dk2 = solve_W(dt * (J @ dk1) - 2 * dk1) + dk1
    return _ros2_transition(J, solve_W, dt), dt * (1.5 * dk1 + 0.5 * dk2)


def _propagate_name(ws, *, scheme):
    if scheme == ws.options.ekf_scheme:
        return "ekf_propagate"
    return "ekf_propagate_" + scheme.replace("-", "_")


@kernel("x_next", "P_next", name=_propagate_name)
def ekf_propagate(ws, x_post: STATE, P_post: STATE_MATRIX, tau: JOINTS, dt: SCALAR,
                  sigma_w: JOINT_MATRIX, sigma_a: SCALAR, theta: THETA, *,
                  scheme="rosenbrock"):
    r"""Predict x̂ from t_k to t_{k+1}, τ held (eqs. 3.4, 4.13), and P by the congruence with a
    transition matrix Φ:

    .. math:: P^- = \Phi P \Phi^T + \tfrac{\Delta}{2}(\Phi \tilde G \tilde G^T \Phi^T
              + \tilde G^+ \tilde G^{+T})

    ``scheme="rosenbrock"`` (default): the mean by one L-stable ROS2 step, Φ its stability
    function at psi_jac (:func:`rosenbrock_step`) — stable for any damping a URDF gives.
    ``"rk4"``: the mean by one RK4 step (the thesis's) and Φ = Σ_{k≤2} (AΔ)^k/k! with A at
    RK4's midpoint stage x̂⁺ + Δ/2 psi(x̂⁺); stable only while |λΔ| < 2.79. ``"rk4-exact"``:
    RK4 and Φ = ∂x_{k+1}/∂x_k by the chain rule through its four stages.

    Departs from the RK4 step of Ṗ = AP + PAᵀ + G̃G̃ᵀ (eq. 3.6 without its measurement term;
    docs/control.md, "Where itogen departs from its specification"): that step is not a congruence
    and lets P go indefinite (−1.6e-5 relative seen without process noise); this form is PSD by
    construction for any Φ and agrees with it to O(Δ²).
    """
    n = ws.n
    psi = ws.function("psi")
    if scheme == "rosenbrock":
        x_next, Phi = rosenbrock_step(ws, x_post, tau, dt, theta)
    elif scheme == "rk4":
        k1 = psi(x_post, tau, theta)
        x_mid = x_post + dt / 2 * k1                    # RK4's second stage point
        x_next = rk4(lambda y: psi(y, tau, theta), x_post, dt, k1=k1)
        Phi = transition_series(sde.drift_jacobian(ws, x_mid, tau, theta), dt)
    elif scheme == "rk4-exact":
        x_next, Phi = rk4_step_exact(ws)(x_post, tau, dt, theta)
    else:
        raise ValueError(f"unknown EKF scheme {scheme!r}; use one of {EKF_SCHEMES}")
    # Φ P Φᵀ + Δ/2 Φ G̃₀G̃₀ᵀ Φᵀ as one congruence of P + Δ/2 G̃₀G̃₀ᵀ (G̃ = [0; G]).
    G0 = sde.noise_map(ws, x_post[:n], sigma_w, sigma_a, theta)
    G1 = sde.noise_map(ws, x_next[:n], sigma_w, sigma_a, theta)
    noise0 = ca.diagcat(ca.SX.zeros(n, n), sym_product(G0, G0))
    noise1 = ca.diagcat(ca.SX.zeros(n, n), sym_product(G1, G1))
    P = sym_product(Phi @ (P_post + dt / 2 * noise0), Phi) + dt / 2 * noise1
    return x_next, P


@kernel("x_next", "Phi", name="rk4_step")
def rk4_step_exact(ws, x: STATE, tau: JOINTS, dt: SCALAR, theta: THETA):
    r"""The RK4 step and its exact Jacobian by the chain rule through the stages (what AD
    computes, from four psi_jac calls):

    .. math:: \partial k_{i+1} = A(y_{i+1})(I + c_i h\,\partial k_i),\quad
              \Phi = I + \tfrac h6(\partial k_1 + 2\partial k_2 + 2\partial k_3
              + \partial k_4)
    """
    psi = ws.function("psi")
    I = ca.SX.eye(2 * ws.n)
    ks, dks, y, dy = [], [], x, I
    for c in (0.5, 0.5, 1.0, None):
        ks.append(psi(y, tau, theta))
        dks.append(sde.drift_jacobian(ws, y, tau, theta) @ dy)
        if c is not None:
            y, dy = x + c * dt * ks[-1], I + c * dt * dks[-1]
    x_next = x + dt / 6 * (ks[0] + 2 * ks[1] + 2 * ks[2] + ks[3])
    Phi = I + dt / 6 * (dks[0] + 2 * dks[1] + 2 * dks[2] + dks[3])
    return x_next, Phi


@kernel("L", "Phi", "Gamma_tau", name="ekf_linearisation")
def ekf_linearisation(ws, x_post: STATE, P: STATE_MATRIX, tau: JOINTS, dt: SCALAR,
                      r_var: SCALAR, theta: THETA):
    """The EKF's sample as a map of its inputs, for the error dynamics: x̂⁺ = x̂ + L(z − Hx̂)
    with the gain ``L`` of P (so ∂x̂⁺/∂z = L, ∂x̂⁺/∂x̂ = I − LH), and its default prediction's
    ∂x̂_{k+1}/∂x̂⁺ = ``Phi`` and ∂x̂_{k+1}/∂τ = ``Gamma_tau`` with psi_jac held at x̂⁺
    (:func:`rosenbrock_sensitivity`)."""
    if ws.options.ekf_scheme != "rosenbrock":
        from itogen.symbolic.dynamics.lagrangian import ModelError

        raise ModelError("linearisation='chained' is written for the EKF's rosenbrock "
                         f"prediction, not ekf_scheme={ws.options.ekf_scheme!r}")
    L = kalman_gain(P, measurement_matrix(ws.n), r_var)
    Phi, Gamma_tau = rosenbrock_sensitivity(ws, x_post, tau, dt, theta)
    return L, Phi, Gamma_tau
