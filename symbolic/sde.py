"""Stochastic robot model: drift psi, its exact Jacobian psi_jac and noise map G (SPEC §2).

.. math:: dq = \\dot q\\,dt, \\quad d\\dot q = M^{-1}(\\tau - N)\\,dt + \\sigma_w M^{-1} dB
"""

from __future__ import annotations

import casadi as ca


def forward_dynamics(model, q, qdot, tau, theta):
    """F = M⁻¹(τ − N) [rad/s²] as an SX expression (eq. 3.1), by a linear solve, not an inverse."""
    M = model.casadi_function("M")(q, theta)
    N = model.casadi_function("N")(q, qdot, theta)
    return ca.solve(M, tau - N)


def psi_expression(model):
    """Symbols ``(x, tau, theta)`` and ``psi = [qdot; F]`` (eq. 3.3)."""
    n = model.n
    x = ca.SX.sym("x", 2 * n)
    tau = ca.SX.sym("tau", n)
    theta = ca.SX.sym("theta", len(model.param_names))
    q, qdot = x[:n], x[n:]
    psi = ca.vertcat(qdot, forward_dynamics(model, q, qdot, tau, theta))
    return x, tau, theta, psi


def psi_function(model) -> ca.Function:
    """``psi(x, tau, theta) -> psi``: the drift of the state x = [q; qdot] (eq. 3.3)."""
    x, tau, theta, psi = psi_expression(model)
    return ca.Function("psi", [x, tau, theta], [psi], ["x", "tau", "theta"], ["psi"])


def psi_jac_function(model) -> ca.Function:
    """``psi_jac(x, tau, theta) -> psi_jac`` = ∂psi/∂x, exact by CasADi (eq. 3.7)."""
    x, tau, theta, psi = psi_expression(model)
    return ca.Function("psi_jac", [x, tau, theta], [ca.jacobian(psi, x)],
                       ["x", "tau", "theta"], ["psi_jac"])


def G_function(model) -> ca.Function:
    """``G(q, sigma_w, theta) -> G`` = σ_w M(q)⁻¹, the noise map of q̈ (eq. 3.1).

    σ_w [N·m·s^½] is the intensity of the white torque noise.
    """
    n = model.n
    q = ca.SX.sym("q", n)
    sigma_w = ca.SX.sym("sigma_w")
    theta = ca.SX.sym("theta", len(model.param_names))
    M = model.casadi_function("M")(q, theta)
    G = sigma_w * ca.solve(M, ca.SX.eye(n))
    return ca.Function("G", [q, sigma_w, theta], [G], ["q", "sigma_w", "theta"], ["G"])
