"""Maximum likelihood through the force EKF's innovations: ``itogen identify --method ml``.

The record is the raw encoders z and the commanded τ. The model is the one ``itogen force``
filters with: dq̇ = M⁻¹(τ + τ_ext − f − N) dt + noise, z = q + noise, τ_ext a random walk. Its
innovations ν_k = z_k − q̂⁻_k with covariances S_k give the exact Gaussian likelihood of the
record (Schweppe 1965), −log L(p, σ) = Σ_k ½ (νᵀS⁻¹ν + log det 2πS), as Chapter 6 uses it for
the slave's gains. It is maximised over the standard parameters p (through the same
consistent parametrisation as ``--method consistent``) and the noise levels σ_q and σ_w:

* **p by Gauss–Newton on the innovations** (the prediction-error method: Ljung 1999, §7 and
  §10.2; Åström 1980). With the filter's gains held at the current p, ν(p') ≈ ν + J (p' − p),
  J_k = −H s_k, and the state's sensitivity follows the filter:
  s_{k+1} = Φ_k (I − K_k H) s_k + G_k. A change dp acts on the arm as a torque −W dp
  (M q̈ + N + f = W p), so G_k = −Φ_k[:, τ_ext] W(q̂_k, q̇̂_k, q̈̂_k) dp — Φ's τ_ext columns are
  exactly the step's response to a torque — with the τ_ext rows 0. Each step minimises
  Σ_k ‖S_k^{-½}(ν_k + J_k dp)‖² plus the log-det prior, physically consistent by
  construction (:func:`~runtime.identification.least_squares.solve_consistent`), and is
  halved until the likelihood does not fall.
* **σ by the likelihood itself**, at each p (:func:`runtime.force.ekf.estimate_noise`, the
  fit ``itogen force`` runs).
* **The CRLB**: the Fisher information of the base parameters, Σ_k J_βᵀ S_k⁻¹ J_β (the
  innovations' mean part; the part through S is second order at 1 kHz), inverted.

The friction offsets f_o are constant torques that the filter's τ_ext states also carry; the
likelihood cannot tell them apart, so they stay at the start fit's values and get no CRLB.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from itogen.runtime.force.ekf import (
    NoiseLevels,
    estimate_noise,
    filter_nll,
    run_filter,
    start_state,
)

#: Gauss–Newton iterations at most, and the relative fall of −log L below which it stops.
ITERATIONS = 10
TOLERANCE = 1e-6
HALVINGS = 5
#: The step lengths tried along each Gauss–Newton direction.
LENGTHS = (1.0, 2.0, 4.0)
#: Fisher-scoring steps at most after Gauss–Newton (the exact gradient, by differences of the
#: likelihood, with the Fisher information as the metric), and the predicted fall of −log L
#: [nats] below which the optimum is reached.
SCORING = 4
SCORING_TOLERANCE = 0.05
#: Where the noise fit starts on the first iteration. σ_f is held at a level that leaves
#: τ_ext a constant (the record is free motion: no force acts, and a random walk would take
#: up the model's error that the parameters are to explain; σ_w and σ_f are then all but
#: interchangeable and the fit wanders between them).
START = NoiseLevels(sigma_q=1e-4, sigma_w=1e-2, sigma_f=1e-6)


@dataclass(frozen=True)
class FilterModel:
    """What the likelihood needs of the arm's generated code: the force observer's ``step``
    and ``chunked`` likelihood (``gen.fast`` callables), and ``theta_of(p)`` → (θ, f_c, f_o)
    of standard parameters p."""

    step: Callable
    chunked: Callable
    theta_of: Callable


def _inputs(fm: FilterModel, p, tau):
    theta, coulomb, offset = fm.theta_of(p)
    return theta, coulomb, tau - offset


def negative_log_likelihood(fm: FilterModel, p, z, tau, dt: float, levels: NoiseLevels,
                            windows=None) -> float:
    """−log L of the record at p and the levels (the generated chunked sum)."""
    theta, coulomb, tau_eff = _inputs(fm, p, tau)
    parts = [slice(None)] if windows is None else windows
    return sum(filter_nll(fm.chunked, z[w], tau_eff[w], dt=dt, theta=theta, levels=levels,
                          coulomb=coulomb) for w in parts)


def innovation_rows(fm: FilterModel, regressor, p, z, tau, dt: float, levels: NoiseLevels,
                    free, windows=None) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`window_rows` of each of ``windows`` (slices of the record, each filtered from
    its own start; None: the whole record), stacked, and their −log L summed."""
    parts = [window_rows(fm, regressor, p, z[w], tau[w], dt, levels, free)
             for w in ([slice(None)] if windows is None else windows)]
    return (np.vstack([a for a, _, _ in parts]), np.concatenate([b for _, b, _ in parts]),
            sum(nll for _, _, nll in parts))


def window_rows(fm: FilterModel, regressor, p, z, tau, dt: float, levels: NoiseLevels,
                free) -> tuple[np.ndarray, np.ndarray, float]:
    """(A, b, −log L): the whitened innovations' Jacobian A = S^{-½} J over the ``free``
    columns of p and b = S^{-½}(J p_free − ν), rows sample by sample (the first sample, which
    has no prediction, left out). ``regressor(q, q̇, q̈) → (K·n) × P`` stacks W."""
    theta, coulomb, tau_eff = _inputs(fm, p, tau)
    run = run_filter(fm.step, z, tau_eff, dt=dt, theta=theta, levels=levels, coulomb=coulomb,
                     keep=True)
    kept = run["kept"]
    K, n = z.shape
    x_post, x_next = kept["x_post"], kept["x_next"]
    qdd = (x_next[:, n:2 * n] - x_post[:, n:2 * n]) / dt
    W = regressor(x_post[:, :n], x_post[:, n:2 * n], qdd).reshape(K, n, -1)[:, :, free]
    r = levels.sigma_q ** 2
    x_prior, P_prior = start_state(z, levels, n)           # where the filter starts
    s = np.zeros((3 * n, len(free)))
    A, b = np.empty((K - 1, n, len(free))), np.empty((K - 1, n))
    for k in range(K):
        S = P_prior[:n, :n] + r * np.eye(n)
        gain = np.linalg.solve(S, P_prior[:, :n].T).T
        if k:
            L = np.linalg.cholesky(S)
            J = -s[:n]
            A[k - 1] = np.linalg.solve(L, J)
            b[k - 1] = np.linalg.solve(L, J @ p[free] - (z[k] - x_prior[:n]))
        s = s - gain @ s[:n]
        Phi = kept["Phi"][k]
        G = -Phi[:, 2 * n:] @ W[k]
        G[2 * n:] = 0.0
        s = Phi @ s + G
        P_prior, x_prior = kept["P_next"][k], x_next[k]
    return A.reshape(-1, len(free)), b.reshape(-1), run["nll"]


def fit_levels(fm: FilterModel, p, z, tau, dt: float, start: NoiseLevels, windows):
    """The maximum-likelihood σ_q and σ_w at p (σ_f held as ``start`` has it), with their
    CRLB."""
    theta, coulomb, tau_eff = _inputs(fm, p, tau)
    return estimate_noise(fm.step, z, tau_eff, dt=dt, theta=theta, start=start,
                          fit=("sigma_q", "sigma_w"), coulomb=coulomb,
                          chunked=fm.chunked, windows=windows)


def maximum_likelihood(fm: FilterModel, regressor, p0, z, tau, dt: float, *, free,
                       solve, valid, windows=None, likelihood_windows=None,
                       progress=None) -> dict:
    """Gauss–Newton on p (the module's docstring), the levels refitted after each step.

    ``free``: the columns of p that move; ``solve(A, b, p) → p'``: the consistent least
    squares of one step over those columns (the others kept); ``valid(p)``: whether p is a
    real arm (a step longer than Gauss–Newton's, tried because its steps fall short where the
    filter's gains move with p, is taken only then). Returns ``p``, ``levels``, ``log_std``
    (the levels' CRLB), ``A`` (the final whitened Jacobian, for the CRLB of p), ``history``
    (−log L before each step) and ``steps`` (the step length taken, per step). ``windows``:
    the slices the levels are fitted on; ``likelihood_windows``: those the parameters' −log L
    sums (None: the whole record)."""
    free = np.asarray(free, int)
    p = np.asarray(p0, float).copy()
    found = fit_levels(fm, p, z, tau, dt, START, windows)
    levels, history, steps = found["levels"], [], []

    def nll_at(candidate):
        try:
            value = negative_log_likelihood(fm, candidate, z, tau, dt, levels,
                                            likelihood_windows)
        except ValueError:                      # a body that is no longer real
            return np.inf
        return value if np.isfinite(value) else np.inf

    for it in range(ITERATIONS):
        A, b, nll = innovation_rows(fm, regressor, p, z, tau, dt, levels, free,
                                    likelihood_windows)
        history.append(nll)
        if progress is not None:
            progress(it, nll)
        direction = solve(A, b, p) - p
        trials = [(nll_at(p + a * direction), a) for a in LENGTHS
                  if a == 1.0 or valid(p + a * direction)]
        best, length = min(trials)
        while not best < nll and length > 2.0 ** -HALVINGS:
            length /= 2
            best = nll_at(p + length * direction)        # convex: still a real arm
        if not best < nll:
            steps.append(0.0)
            break
        p, settled = p + length * direction, nll - best < TOLERANCE * abs(nll)
        steps.append(length)
        found = fit_levels(fm, p, z, tau, dt, levels, windows)
        levels = found["levels"]
        if settled:
            break
    A, b, nll = innovation_rows(fm, regressor, p, z, tau, dt, levels, free,
                                    likelihood_windows)
    scoring = 0
    for _ in range(SCORING):
        gradient = gradient_of(nll_at, p, nll, A, free)
        F = A.T @ A
        step = np.linalg.lstsq(F, gradient, rcond=1e-12)[0]
        if 0.5 * gradient @ step < SCORING_TOLERANCE:   # the predicted fall of −log L
            break
        # the same quadratic model, ‖A dp + c‖²/2 with Aᵀc = g, in the consistent solve
        direction = solve(A, A @ p[free] - A @ step, p) - p
        length, best = 1.0, nll_at(p + direction)
        while not best < nll and length > 2.0 ** -HALVINGS:
            length /= 2
            best = nll_at(p + length * direction)
        if not best < nll:
            break
        p, scoring = p + length * direction, scoring + 1
        A, b, nll = innovation_rows(fm, regressor, p, z, tau, dt, levels, free,
                                    likelihood_windows)
    history.append(nll)
    return {"p": p, "levels": levels, "log_std": found["log_std"], "A": A,
            "history": history, "steps": steps, "iterations": len(steps),
            "scoring_steps": scoring}


def gradient_of(nll_at, p, nll, A, free) -> np.ndarray:
    """∂(−log L)/∂p over the free columns by forward differences of the exact likelihood,
    a step of a tenth of each column's CRLB σ (from the Fisher information AᵀA), along the
    columns the information sees (the rest have no gradient)."""
    F = A.T @ A
    sigma = np.sqrt(np.clip(np.diag(np.linalg.pinv(F, rcond=1e-12)), 0, None))
    gradient = np.zeros(A.shape[1])
    for j in np.flatnonzero(np.diag(F) > 1e-12 * np.diag(F).max()):
        h = 0.1 * sigma[j] if sigma[j] > 0 else 1e-6
        e = np.zeros_like(p)
        e[free[j]] = h
        ahead = nll_at(p + e)
        gradient[j] = ((ahead - nll) / h if np.isfinite(ahead)
                       else (nll - nll_at(p - e)) / h)        # at the edge of real bodies
    return gradient


def crlb(A: np.ndarray, columns) -> np.ndarray:
    """Cov of the parameters at ``columns`` of A (the whitened innovations' Jacobian): the
    inverse of their Fisher information AᵀA."""
    B = A[:, list(columns)]
    return np.linalg.pinv(B.T @ B)
