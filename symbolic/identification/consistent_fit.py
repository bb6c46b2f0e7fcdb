"""The physically consistent least-squares fit as an NLP: every body a real body by
construction, a log-det divergence prior toward the URDF.

Over x = (θ_b of every massive body, log-Cholesky, :mod:`.consistency`; φ the friction),

    minimise  ½ ‖W p(x) − τ‖² / σ²  +  λ Σ_b D(J(θ_b) ‖ J_b⁰)

with p(x) = (π(θ), φ) the standard parameters, W the stacked regressor of a record (τ its
torques, σ their noise), J_b⁰ the URDF's pseudo-inertias, and λ the prior's weight (chosen on a
validation record by the caller; Lee, Wensing & Park 2019). The record enters only through
WᵀW, Wᵀτ and τᵀτ, so the NLP's size does not grow with its length. A massless body of the
URDF (J⁰ singular) stays massless.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from itogen.symbolic.identification.consistency import (
    log_cholesky_of,
    log_det_divergence,
    parameters_of_log_cholesky,
    pseudo_inertia,
)


@dataclass(frozen=True, eq=False)
class ConsistentFit:
    """The NLP ``problem`` ({"x", "f"}) for ``ca.nlpsol``, its start ``x0`` (the URDF),
    ``standard(x) → p`` (a CasADi Function) that maps a solution back to the standard
    parameters and friction, ``divergence(x) → Σ_b D`` the prior term without its weight, and
    ``massive`` the bodies that x moves."""

    problem: dict
    x0: np.ndarray
    standard: ca.Function
    divergence: ca.Function
    massive: tuple[int, ...]


def consistent_fit(W: np.ndarray, tau: np.ndarray, prior_pi: np.ndarray,
                   prior_friction: np.ndarray, *, sigma: float, weight: float) -> ConsistentFit:
    """The fit of the module's docstring. ``W``: (rows × (10·bodies + friction)) with the
    inertial columns first, ``tau`` its rows' torques, ``prior_pi`` (10·bodies) and
    ``prior_friction`` the URDF's values, ``sigma`` > 0 [N·m], ``weight`` λ ≥ 0.

    Raises
    ------
    ValueError
        Shapes that do not agree, or a non-positive sigma or negative weight, named.
    """
    W, tau = np.asarray(W, float), np.asarray(tau, float).ravel()
    prior_pi, prior_friction = (np.asarray(v, float).ravel() for v in (prior_pi, prior_friction))
    n_pi, n_f = len(prior_pi), len(prior_friction)
    if n_pi % 10 or W.shape != (len(tau), n_pi + n_f):
        raise ValueError(f"W must be rows × (len(prior_pi) + len(prior_friction)) = "
                         f"{len(tau)} × {n_pi + n_f} with len(prior_pi) a multiple of 10, got "
                         f"W {W.shape}, prior_pi {n_pi}")
    if not sigma > 0 or not weight >= 0:
        raise ValueError(f"sigma must be > 0 and weight ≥ 0, got sigma={sigma!r}, "
                         f"weight={weight!r}")
    bodies = prior_pi.reshape(-1, 10)
    massive = tuple(b for b, pi in enumerate(bodies) if pi[0] > 0)
    x = ca.SX.sym("x", 10 * len(massive) + n_f)
    parts, prior_terms = [], []
    for b, pi0 in enumerate(bodies):
        if b not in massive:
            parts.append(ca.DM.zeros(10))
            continue
        k = massive.index(b)
        pi = parameters_of_log_cholesky(x[10 * k:10 * k + 10])
        parts.append(pi)
        J0 = np.array(ca.evalf(pseudo_inertia(ca.DM(pi0))))
        prior_terms.append(log_det_divergence(pseudo_inertia(pi), J0))
    p = ca.vertcat(*parts, x[10 * len(massive):])
    gram, moment = ca.DM(W.T @ W), ca.DM(W.T @ tau)
    squares = 0.5 * (ca.bilin(gram, p, p) - 2 * ca.dot(moment, p) + float(tau @ tau)) / sigma**2
    divergence = sum(prior_terms, ca.SX(0))
    f = squares + weight * divergence
    x0 = np.concatenate([*(log_cholesky_of(bodies[b]) for b in massive), prior_friction])
    return ConsistentFit(problem={"x": x, "f": f}, x0=x0,
                         standard=ca.Function("standard", [x], [p], ["x"], ["p"]),
                         divergence=ca.Function("divergence", [x], [divergence], ["x"], ["D"]),
                         massive=massive)
