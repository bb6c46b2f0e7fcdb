"""The physically consistent least-squares fit as an NLP: every body a real body by
construction, a log-det divergence prior toward the URDF.

Over x = (θ_b of every massive body, log-Cholesky, :mod:`.consistency`; φ the friction),

    minimise  ½ ‖W p(x) − τ‖² / σ²  +  λ Σ_b D(J(θ_b) ‖ J_b⁰)

with p(x) = (π(θ), φ) the standard parameters, W the stacked regressor of a record (τ its
torques, σ their noise), J_b⁰ the URDF's pseudo-inertias, and λ the prior's weight (chosen on a
validation record by the caller; Lee, Wensing & Park 2019). The record enters only through
WᵀW, Wᵀτ and τᵀτ, so the NLP's size does not grow with its length; they and λ are the NLP's
parameters, so one NLP (and one solver) serves every record and weight of the same URDF. A
massless body of the URDF (J⁰ singular) stays massless.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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
    """The NLP ``problem`` ({"x", "f", "p"}) for ``ca.nlpsol``, its start ``x0`` (the URDF),
    ``standard(x) → p`` (a CasADi Function) that maps a solution back to the standard
    parameters and friction, ``divergence(x) → Σ_b D`` the prior term without its weight,
    ``massive`` the bodies that x moves, and ``parameters`` the values of the problem's "p"
    for one record and weight (None: :func:`consistent_problem`'s, for any)."""

    problem: dict
    x0: np.ndarray
    standard: ca.Function
    divergence: ca.Function
    massive: tuple[int, ...]
    parameters: np.ndarray | None = None


def consistent_problem(prior_pi: np.ndarray, prior_friction: np.ndarray) -> ConsistentFit:
    """The fit of the module's docstring for a URDF's ``prior_pi`` (10·bodies) and
    ``prior_friction``, its parameters "p" = (vec WᵀW/σ², Wᵀτ/σ², τᵀτ/σ², λ) left open
    (:func:`fit_parameters`)."""
    prior_pi, prior_friction = (np.asarray(v, float).ravel() for v in (prior_pi, prior_friction))
    n_pi, n_f = len(prior_pi), len(prior_friction)
    if n_pi % 10:
        raise ValueError(f"len(prior_pi) must be a multiple of 10, got {n_pi}")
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
    size = n_pi + n_f
    gram, moment = ca.SX.sym("gram", size, size), ca.SX.sym("moment", size)
    squares, weight = ca.SX.sym("squares"), ca.SX.sym("weight")
    divergence = sum(prior_terms, ca.SX(0))
    f = 0.5 * (ca.bilin(gram, p, p) - 2 * ca.dot(moment, p) + squares) + weight * divergence
    x0 = np.concatenate([*(log_cholesky_of(bodies[b]) for b in massive), prior_friction])
    return ConsistentFit(problem={"x": x, "f": f,
                                  "p": ca.vertcat(ca.vec(gram), moment, squares, weight)},
                         x0=x0, standard=ca.Function("standard", [x], [p], ["x"], ["p"]),
                         divergence=ca.Function("divergence", [x], [divergence], ["x"], ["D"]),
                         massive=massive)


def fit_parameters(W: np.ndarray, tau: np.ndarray, *, sigma: float,
                   weight: float) -> np.ndarray:
    """The values of :func:`consistent_problem`'s "p" for the record (W, τ), σ and λ.

    Raises
    ------
    ValueError
        Shapes that do not agree, or a non-positive sigma or negative weight, named.
    """
    W, tau = np.asarray(W, float), np.asarray(tau, float).ravel()
    if W.ndim != 2 or W.shape[0] != len(tau):
        raise ValueError(f"W must have a row per torque ({len(tau)}), got W {W.shape}")
    if not sigma > 0 or not weight >= 0:
        raise ValueError(f"sigma must be > 0 and weight ≥ 0, got sigma={sigma!r}, "
                         f"weight={weight!r}")
    scale = 1.0 / sigma ** 2
    return np.concatenate([(W.T @ W * scale).ravel(order="F"), W.T @ tau * scale,
                           [float(tau @ tau) * scale, weight]])


def consistent_fit(W: np.ndarray, tau: np.ndarray, prior_pi: np.ndarray,
                   prior_friction: np.ndarray, *, sigma: float, weight: float) -> ConsistentFit:
    """The fit of the module's docstring, with its parameters. ``W``: (rows × (10·bodies +
    friction)) with the inertial columns first, ``tau`` its rows' torques, ``prior_pi``
    (10·bodies) and ``prior_friction`` the URDF's values, ``sigma`` > 0 [N·m], ``weight``
    λ ≥ 0.

    Raises
    ------
    ValueError
        Shapes that do not agree, or a non-positive sigma or negative weight, named.
    """
    W, tau = np.asarray(W, float), np.asarray(tau, float).ravel()
    n_pi, n_f = np.size(prior_pi), np.size(prior_friction)
    if n_pi % 10 or W.shape != (len(tau), n_pi + n_f):
        raise ValueError(f"W must be rows × (len(prior_pi) + len(prior_friction)) = "
                         f"{len(tau)} × {n_pi + n_f} with len(prior_pi) a multiple of 10, got "
                         f"W {W.shape}, prior_pi {n_pi}")
    values = fit_parameters(W, tau, sigma=sigma, weight=weight)
    return replace(consistent_problem(prior_pi, prior_friction), parameters=values)
