"""The generalized momentum observer, discrete (De Luca & Mattone 2005; Haddadin, De Luca &
Albu-Schäffer 2017, "Robot Collisions", §5): the field's standard estimate of the external joint
torque from q, q̇ and the commanded τ, the yardstick of itogen's force estimates.

With p = M(q) q̇ and Ṁ = C + Cᵀ, the arm's momentum obeys ṗ = τ + τ_ext − β(q, q̇), where
β = N − Ṁ q̇ (gravity, damping and −Cᵀq̇). The residual r = K_O (p − p(0) − ∫(τ − β + r) dt)
then follows ṙ = K_O (τ_ext − r): a first-order filter of τ_ext with no q̈ and no M⁻¹.
"""

from __future__ import annotations

import casadi as ca

from itogen.symbolic.dynamics.friction import coulomb_torque
from itogen.symbolic.kernels import JOINTS, SCALAR, THETA, kernel


def momentum_terms(ws, q, qdot, theta):
    """p = M q̇ and β = N − Ṁ q̇, with Ṁ q̇ = ∂(M(q) q̇)/∂q · q̇ exactly (q̇ held)."""
    M = ws.function("M")(q, theta)
    p = M @ qdot
    beta = ws.function("N")(q, qdot, theta) - ca.jtimes(p, q, qdot)
    return p, beta


@kernel("r", "integral_next", "u")
def momentum_observer_step(ws, q: JOINTS, qdot: JOINTS, tau: JOINTS, integral: JOINTS,
                           u_prev: JOINTS, r_prev: JOINTS, p0: JOINTS, K_O: JOINTS,
                           dt: SCALAR, coulomb: JOINTS, v_eps: SCALAR, theta: THETA):
    """Sample k of the discrete observer, the integral by the trapezoid rule:

    .. math:: u_k = \\tau_k - \\beta_k - f_c \\tanh(\\dot q_k/v_\\varepsilon),\\quad
              I_k = I_{k-1} + \\Delta\\big(\\tfrac12(u_{k-1} + u_k) + r_{k-1}\\big),\\quad
              r_k = K_O (p_k - p_0 - I_k)

    The survey's forward Euler leaves a bias ½Δ·d(τ − β)/dt in free motion (measured on the
    double pendulum at 1 kHz: 4e-3 N·m, 1 % of its step); the trapezoid's is O(Δ²). ``integral``,
    ``u_prev``, ``r_prev``: the previous sample's outputs (the first sample: ``dt`` = 0 and
    zeros, which gives I₀ = 0 and r₀ = 0 with ``p0`` its p). ``K_O``: diagonal gains [1/s];
    r converges to a constant τ_ext by (1 − K_O Δ) a sample, stable for K_O Δ < 2. ``coulomb``
    [N·m], ``v_eps`` [rad/s]: the joints' dry friction, as the force EKF takes it."""
    p, beta = momentum_terms(ws, q, qdot, theta)
    u = tau - beta - coulomb_torque(qdot, coulomb, v_eps)[0]
    integral = integral + dt * (0.5 * (u_prev + u) + r_prev)
    return K_O * (p - p0 - integral), integral, u


@kernel("p")
def momentum(ws, q: JOINTS, qdot: JOINTS, theta: THETA):
    """The generalized momentum p = M(q) q̇ [N·m·s] (the observer's p0 at its first sample)."""
    return momentum_terms(ws, q, qdot, theta)[0]
