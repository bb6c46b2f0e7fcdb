"""Negative log-likelihood of the slave's gains and its IPOPT problem (thesis 6.16, 6.28).

Given the record's sufficient statistics J₀ = Σ X̃ᵀX̃, b₀ = Σ X̃ᵀξ̃, c₀ = Σ ξ̃ᵀξ̃ (whitened,
:func:`symbolic.estimation.master_slave.normal_equations_function`) the conditional Gaussian
likelihood is exact and small, whatever the record length:

.. math:: -\\log p = \\frac{c_0 - 2\\kappa^T b_0 + \\kappa^T J_0 \\kappa}{2\\sigma_E^2}
          + nN \\log \\sigma_E + \\text{const}
"""

from __future__ import annotations

import casadi as ca

from itogen.symbolic.entries import Entry


def negative_log_likelihood(J0, b0, c0, count, kappa, log_sigma):
    """−log p up to a constant (eqs. 6.16/6.28), with ``count`` = n·N scalar residuals."""
    quadratic = c0 - 2 * ca.dot(kappa, b0) + ca.bilin(J0, kappa, kappa)
    return 0.5 * ca.exp(-2 * log_sigma) * quadratic + count * log_sigma


def mle_nlp(n: int, *, estimate_sigma: bool) -> ca.Function:
    """IPOPT on −log p over κ = [vec Kp; vec Kd] (and log σ_E when ``estimate_sigma``).

    Parameters ``p = [vec J₀; b₀; c₀; n·N; log σ_E]`` (the last ignored when estimated).
    Structure such as diagonal gains is imposed by fixing entries with ``lbx = ubx = 0``.
    The objective is divided by n·N so that IPOPT's tolerances are relative. Written in MX:
    J₀ is one (2n²)² matrix node, so the problem and its derivatives stay small for any n
    (in SX the 7-joint problem serialized to 15 MB).
    """
    m = 2 * n * n
    J0, b0 = ca.MX.sym("J0", m, m), ca.MX.sym("b0", m)
    c0, count, log_sigma_p = ca.MX.sym("c0"), ca.MX.sym("count"), ca.MX.sym("log_sigma")
    kappa = ca.MX.sym("kappa", m)
    log_sigma = ca.MX.sym("log_sigma_e") if estimate_sigma else log_sigma_p
    x = ca.vertcat(kappa, log_sigma) if estimate_sigma else kappa
    f = negative_log_likelihood(J0, b0, c0, count, kappa, log_sigma) / count
    p = ca.vertcat(ca.vec(J0), b0, c0, count, log_sigma_p)
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.tol": 1e-14, "ipopt.fixed_variable_treatment": "make_constraint"}
    name = "mle_nlp_sigma" if estimate_sigma else "mle_nlp"
    return ca.nlpsol(name, "ipopt", {"x": x, "p": p, "f": f}, opts)


def generated(ws, *, sx_only: bool = False) -> dict[str, list]:
    """The slave's MLE solvers (serialized only, no C), in the ``solvers`` group."""
    if sx_only:
        return {}
    return {"solvers": [Entry(mle_nlp(ws.n, estimate_sigma=sigma), compiled=False)
                        for sigma in (False, True)]}
