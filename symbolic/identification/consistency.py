"""Physical consistency by construction: a body's ten standard parameters from the log-Cholesky
factor of its pseudo-inertia, and the log-det divergence toward a prior.

The pseudo-inertia of π = (m, h, I_o) (h = m c, I_o the inertia about the body frame's origin,
:mod:`itogen.symbolic.dynamics.regressor`'s order) is (Wensing, Kim & Slotine 2017)

    J = [[Σ, h], [hᵀ, m]],   Σ = ½ tr(I_o) 1 − I_o   (the second moment of the mass),

and π is the parameters of a real mass distribution iff J ≻ 0 (mass > 0, and the inertia about
the centre of mass positive and within the triangle inequality). Rucker & Wensing (2022) write
J = U Uᵀ with

    U = e^α [[e^{d₁}, s₁₂, s₁₃, t₁], [0, e^{d₂}, s₂₃, t₂], [0, 0, e^{d₃}, t₃], [0, 0, 0, 1]],

so that every θ = (α, d₁, d₂, d₃, s₁₂, s₂₃, s₁₃, t₁, t₂, t₃) ∈ ℝ¹⁰ is a consistent body and every
consistent body is one θ (:func:`log_cholesky_of`). A prior J₀ (the URDF's) enters as the
Bregman divergence of −log det (Lee, Wensing & Park 2019):

    D(J ‖ J₀) = −log det(J₀⁻¹ J) + tr(J₀⁻¹ J) − 4  ≥ 0,  = 0 iff J = J₀.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from itogen.symbolic.dynamics.regressor import inertia_matrix

#: θ's entries per body, after ``<link name>.``.
LOG_CHOLESKY_FIELDS = ("alpha", "d1", "d2", "d3", "s12", "s23", "s13", "t1", "t2", "t3")


def pseudo_inertia(pi):
    """J (4 × 4) of a body's ten standard parameters ``pi`` (SX or DM): linear in them."""
    I_o = inertia_matrix(pi)
    sigma = 0.5 * ca.trace(I_o) * ca.DM.eye(3) - I_o
    h = ca.vertcat(pi[1], pi[2], pi[3])
    return ca.vertcat(ca.horzcat(sigma, h), ca.horzcat(h.T, pi[0]))


def parameters_of_pseudo_inertia(J):
    """The ten standard parameters of a pseudo-inertia J (the inverse of
    :func:`pseudo_inertia`: I_o = tr(Σ) 1 − Σ)."""
    sigma = J[0:3, 0:3]
    I_o = ca.trace(sigma) * ca.DM.eye(3) - sigma
    return ca.vertcat(J[3, 3], J[0, 3], J[1, 3], J[2, 3], I_o[0, 0], I_o[0, 1], I_o[1, 1],
                      I_o[0, 2], I_o[1, 2], I_o[2, 2])


def log_cholesky_factor(theta):
    """U of θ (:data:`LOG_CHOLESKY_FIELDS`), upper triangular, J = U Uᵀ (Rucker & Wensing 2022)."""
    alpha, d1, d2, d3, s12, s23, s13, t1, t2, t3 = (theta[k] for k in range(10))
    U = ca.vertcat(ca.horzcat(ca.exp(d1), s12, s13, t1), ca.horzcat(0, ca.exp(d2), s23, t2),
                   ca.horzcat(0, 0, ca.exp(d3), t3), ca.horzcat(0, 0, 0, 1))
    return ca.exp(alpha) * U


def parameters_of_log_cholesky(theta):
    """π of θ: a physically consistent body for every θ ∈ ℝ¹⁰."""
    U = log_cholesky_factor(theta)
    return parameters_of_pseudo_inertia(U @ U.T)


def log_cholesky_of(pi) -> np.ndarray:
    """θ of a consistent body's numeric π (the inverse of :func:`parameters_of_log_cholesky`).

    Raises
    ------
    ValueError
        ``pi`` whose pseudo-inertia is not positive definite (not a real body), naming its
        smallest eigenvalue.
    """
    J = np.array(ca.evalf(pseudo_inertia(ca.DM(np.asarray(pi, float)))))
    eig = np.linalg.eigvalsh(J)
    if eig[0] <= 0:
        raise ValueError(f"pi is not a physically consistent body: its pseudo-inertia's "
                         f"smallest eigenvalue is {eig[0]:.3g} (≤ 0)")
    flip = np.eye(4)[::-1]                         # J = U Uᵀ, U upper: Cholesky of the flip
    U = flip @ np.linalg.cholesky(flip @ J @ flip) @ flip
    a = U[3, 3]
    return np.array([np.log(a), *np.log(np.diag(U)[:3] / a), U[0, 1] / a, U[1, 2] / a,
                     U[0, 2] / a, *(U[:3, 3] / a)])


def log_det_divergence(J, J0):
    """D(J ‖ J₀) = −log det(J₀⁻¹ J) + tr(J₀⁻¹ J) − 4 (Lee, Wensing & Park 2019): ≥ 0, zero only
    at J = J₀, J symbolic and J₀ numeric (the prior)."""
    J0 = np.asarray(J0, float)
    A = ca.DM(np.linalg.inv(J0)) @ J
    return -ca.log(ca.det(J)) + np.log(np.linalg.det(J0)) + ca.trace(A) - 4


def urdf_inertial_of(pi) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, centre of mass c, inertia about c) of a numeric π, in the body frame, as a URDF's
    ``<inertial>`` (with no rotation) holds them: c = h/m, I_c = I_o − m [c]×[c]×ᵀ."""
    pi = np.asarray(pi, float)
    m = pi[0]
    if not m > 0:
        raise ValueError(f"pi has mass {m!r}: a URDF inertial needs mass > 0")
    c = pi[1:4] / m
    I_o = np.array(ca.evalf(inertia_matrix(ca.DM(pi))))
    C = np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
    return float(m), c, I_o - m * C @ C.T
