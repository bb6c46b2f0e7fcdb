"""What the observers share: finiteness tests, the symmetric product, RK4, G̃ and H."""

from __future__ import annotations

import casadi as ca

from itogen.symbolic.stochastic.sde import noise_map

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


def G_tilde(ws, q, sigma_w, sigma_a, theta):
    """G̃ = [0; M(q)⁻¹Σ_w + σ_a I] (2n × n), the noise map of the state (eq. 3.3)."""
    G = noise_map(ws, q, sigma_w, sigma_a, theta)
    return ca.vertcat(ca.SX.zeros(ws.n, ws.n), G)


def measurement_matrix(n):
    """H = [I_n 0]: the encoders measure positions only."""
    return ca.horzcat(ca.SX.eye(n), ca.SX.zeros(n, n))
