"""Feedback gain laws: the thesis's energy-constrained gain (3.30), its Lyapunov variant, NLP.

The gain K̃ (2n × 2n, upper n rows zero) maximises Tr(W f fᵀ K̃ᵀ) subject to T K̃ = 0 and
Tr(K̃ Q_t K̃ᵀ) = E (problem 3.24/3.26). W = psi_jac is the thesis's law;
W = S, the Lyapunov matrix of the nominal computed-torque error dynamics, is this project's
variant. Both have the closed form

.. math:: \\tilde K = \\sqrt{E}\\, \\Pi W f f^T Q_t^{-1} /
          \\sqrt{(f^T Q_t^{-1} f)(f^T W^T \\Pi W f)}

with Π = diag(0, I) (the matrix the thesis prints as "Q" in 3.30).
"""

from __future__ import annotations

import casadi as ca

from itogen.symbolic.dynamics.linalg import spd_solve
from itogen.symbolic.entries import Entry
from itogen.symbolic.kernels import SCALAR, STATE, STATE_MATRIX, kernel

#: Default guard on the two quadratic forms of (3.30).
EPS_GAIN = 1e-18


def selector_Pi(n):
    """Π = diag(0_n, I_n): keeps the acceleration rows (the thesis's "Q" in 3.30)."""
    return ca.diagcat(ca.SX.zeros(n, n), ca.SX.eye(n))


def energy_gain(W, f, E, Q_t, K_prev, eps_gain):
    """K̃ of (3.30) for a weight W, guarded: keep K_prev (2n × 2n) when a form is < eps_gain.

    Returns ``(K_tilde, guarded)``.
    """
    n2 = f.shape[0]
    Pi = selector_Pi(n2 // 2)
    Qinv_f = spd_solve(Q_t, f)                       # Q_t⁻¹ f, Q_t ≻ 0
    a = ca.dot(f, Qinv_f)                            # fᵀ Q_t⁻¹ f
    PiWf = Pi @ W @ f
    b = ca.dot(PiWf, PiWf)                           # fᵀ Wᵀ Π W f (Π idempotent)
    ok = ca.logic_and(a >= eps_gain, b >= eps_gain)
    scale = ca.sqrt(E) / ca.sqrt(ca.if_else(ok, a * b, 1))
    K_tilde = scale * PiWf @ Qinv_f.T                # Eq. (3.30)
    return ca.if_else(ok, K_tilde, K_prev), 1 - ok


@kernel("K_tilde", "guarded", name="energy_gain")
def energy_gain_kernel(ws, W: STATE_MATRIX, f: STATE, E: SCALAR, Q_t: STATE_MATRIX,
                       K_prev: STATE_MATRIX, eps_gain: SCALAR.named("eps")):
    """``energy_gain``: the kernel of :func:`energy_gain` that the control steps call."""
    return energy_gain(W, f, E, Q_t, K_prev, eps_gain)


def energy_multiplier(W, f, E, Q_t):
    """λ of (3.29): the multiplier of the energy constraint.

    .. math:: \\lambda = \\frac{1}{2\\sqrt{E}}\\sqrt{(f^T Q_t^{-1} f)(f^T W^T \\Pi W f)}
    """
    Pi = selector_Pi(f.shape[0] // 2)
    PiWf = Pi @ W @ f
    return ca.sqrt(ca.dot(f, ca.solve(Q_t, f)) * ca.dot(PiWf, PiWf)) / (2 * ca.sqrt(E))


def lyapunov_S(n, omega0, zeta0):
    """S ≻ 0 with A0ᵀ S + S A0 = −I for A0 = [[0, I], [−ω0² I, −2ζ0ω0 I]].

    A0 is block-scalar, so S = [[s11 I, s12 I], [s12 I, s22 I]] with the 2 × 2 solution
    s12 = 1/(2a), s22 = (1 + 1/a)/(2b), s11 = b s12 + a s22, a = ω0², b = 2ζ0ω0.
    """
    a, b = omega0**2, 2 * zeta0 * omega0
    s12 = 1 / (2 * a)
    s22 = (1 + 1 / a) / (2 * b)
    s11 = b * s12 + a * s22
    I = ca.SX.eye(n)
    return ca.vertcat(ca.horzcat(s11 * I, s12 * I), ca.horzcat(s12 * I, s22 * I))


def _gain_builder(name, weight_name, n):
    n2 = 2 * n
    f = ca.SX.sym("f", n2)
    W = ca.SX.sym(weight_name, n2, n2)
    E = ca.SX.sym("E")
    Q_t = ca.SX.sym("Q_t", n2, n2)
    K_tilde, _ = energy_gain(W, f, E, Q_t, ca.SX.zeros(n2, n2), EPS_GAIN)
    lam = energy_multiplier(W, f, E, Q_t)
    return ca.Function(name, [f, W, E, Q_t], [K_tilde, lam],
                       ["f", weight_name, "E", "Q_t"], ["K_tilde", "lambda"])


def gain_thesis(n: int) -> ca.Function:
    """``gain_thesis(f, psi_jac, E, Q_t) -> (K_tilde, lambda)``, eq. (3.30) with W = psi_jac."""
    return _gain_builder("gain_thesis", "psi_jac", n)


def gain_lyapunov(n: int) -> ca.Function:
    """``gain_lyapunov(f, S, E, Q_t) -> (K_tilde, lambda)``, (3.30) with W = S."""
    return _gain_builder("gain_lyapunov", "S", n)


def gain_nlp(n: int, *, convex: bool = False) -> ca.Function:
    """IPOPT on problem (3.26) over all 4n² entries of K̃.

    Parameters ``p = [f; vec(W); E; vec(Q_t)]``; constraints ``g = [vec(T K̃); Tr(K̃ Q_t K̃ᵀ)]``
    with ``T K̃ = 0`` and the energy ``= E`` (or ``≤ E`` when ``convex``, set by the bounds the
    caller passes). Objective −Tr(W f fᵀ K̃ᵀ). IPOPT's ``lam_g`` of the energy row is the λ of
    (3.29) (CasADi: ∇f + ∇gᵀ λ_g = 0).
    """
    n2 = 2 * n
    K = ca.MX.sym("K_tilde", n2, n2)        # MX: matrix nodes, small for any n
    f = ca.MX.sym("f", n2)
    W = ca.MX.sym("W", n2, n2)
    E = ca.MX.sym("E")
    Q_t = ca.MX.sym("Q_t", n2, n2)
    T = ca.horzcat(ca.DM.eye(n), ca.DM.zeros(n, n))
    # Eq. (3.24) as inner products: Tr(W f fᵀ K̃ᵀ) = (K̃ f)·(W f), Tr(K̃ Q_t K̃ᵀ) = ⟨K̃ Q_t, K̃⟩.
    # The traces of matrix products made IPOPT's MX Hessian cost ~n⁸ to build (n = 10: 7.2 s
    # and 5.3 MB serialized; the 16-joint hand: ~10 min); these: 0.01 s and 0.6 MB.
    objective = -ca.dot(K @ f, W @ f)                        # Eq. (3.24), maximised
    g = ca.vertcat(ca.vec(T @ K), ca.dot(K @ Q_t, K))        # Eq. (3.24) constraints
    p = ca.vertcat(f, ca.vec(W), E, ca.vec(Q_t))
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-12,
            "ipopt.sb": "yes"}
    name = "gain_nlp_convex" if convex else "gain_nlp"
    return ca.nlpsol(name, "ipopt", {"x": ca.vec(K), "p": p, "f": objective, "g": g}, opts)


def generated(ws, *, sx_only: bool = False) -> dict[str, list]:
    """The gain problem's IPOPT solvers (serialized only, no C), in the ``solvers`` group."""
    if sx_only:
        return {}
    return {"solvers": [Entry(gain_nlp(ws.n), compiled=False),
                        Entry(gain_nlp(ws.n, convex=True), compiled=False)]}
