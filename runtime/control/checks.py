"""The Chapter 3–4 check: IPOPT on the gain problem (3.26) against its closed form (3.30)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from itogen.runtime.core.checks import Check, claim
from itogen.runtime.model.checks import SEED


def _feasible_start(n, E, Q, W, f, rng):
    """A K̃ with T K̃ = 0, Tr(K̃ Q K̃ᵀ) = E and a positive objective of (3.26)."""
    K0 = np.vstack([np.zeros((n, 2 * n)), rng.standard_normal((n, 2 * n))])
    K0 *= np.sqrt(E / np.trace(K0 @ Q @ K0.T))
    return -K0 if np.trace(W @ np.outer(f, f) @ K0.T) < 0 else K0


def check_gain_nlp(law: str) -> Callable[[], Check]:
    """IPOPT on (3.26), equality and convex forms, against the closed form (3.30) and λ (3.29)."""

    def run() -> Check:
        import casadi as ca

        from itogen.runtime.core.loader import load
        from itogen.symbolic.control.energy_gain import gain_nlp, lyapunov_S

        gen = load("phantom_omni", require_compiled=False)
        n, rng = gen.n, np.random.default_rng(SEED + 3)
        closed_form = gen.gain_thesis if law == "thesis" else gen.gain_lyapunov
        S = np.array(ca.evalf(lyapunov_S(n, 20.0, 0.7)))
        worst_K = worst_lam = 0.0
        statuses = set()
        for convex in (False, True):
            solver = gain_nlp(n, convex=convex)
            for trial in range(4):
                x = np.concatenate([rng.uniform(-0.5, 0.5, n), rng.uniform(-1, 1, n)])
                W = (np.array(gen.psi_jac(x=x, tau=rng.uniform(-0.1, 0.1, n),
                                          theta=gen.theta_nominal)["psi_jac"])
                     if law == "thesis" else S)
                f = 0.01 * rng.standard_normal(2 * n)
                E = float(10.0 ** rng.uniform(2, 6))
                B = rng.standard_normal((2 * n, 2 * n))
                Q = np.eye(2 * n) if trial == 0 else B @ B.T + 2 * n * np.eye(2 * n)
                K_an, lam = closed_form(f, W, E, Q)
                K_an, lam = np.array(K_an), float(lam)
                K0 = _feasible_start(n, E, Q, W, f, rng)
                p = np.concatenate([f, W.ravel(order="F"), [E], Q.ravel(order="F")])
                zeros = np.zeros(2 * n * n)
                sol = solver(x0=K0.ravel(order="F"), p=p,
                             lbg=np.concatenate([zeros, [-np.inf if convex else E]]),
                             ubg=np.concatenate([zeros, [E]]))
                statuses.add(solver.stats()["return_status"])
                K = np.array(sol["x"]).reshape(2 * n, 2 * n, order="F")
                worst_K = max(worst_K, np.linalg.norm(K - K_an) / np.linalg.norm(K_an))
                lam_ipopt = float(sol["lam_g"][-1])   # CasADi: ∇f + ∇gᵀλ = 0, so λ > 0
                worst_lam = max(worst_lam, abs(lam_ipopt - lam) / lam)
        worst = max(worst_K, worst_lam)
        return claim(f"gain_nlp_equals_closed_form[{law}]", "max relative error", worst, "≤",
                     1e-6,
                     f"IPOPT on (3.26), = E and ≤ E forms, 8 problems (Q_t = I and random SPD): "
                     f"‖K̃−K̃_3.30‖/‖K̃‖ ≤ {worst_K:.1e}, |λ−λ_3.29|/λ ≤ {worst_lam:.1e}; "
                     f"IPOPT: {', '.join(sorted(statuses))}")

    run.__name__ = f"gain_nlp_equals_closed_form[{law}]"
    return run


def control_checks(*, quick: bool = False, memo=None) -> list[Callable[[], Check]]:
    """The gain problem's IPOPT solution against its closed form, for both energy laws (they
    share nothing with the report: ``memo`` is left)."""
    return [check_gain_nlp("thesis"), check_gain_nlp("lyapunov")]
