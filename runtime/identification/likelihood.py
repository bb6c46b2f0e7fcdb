"""Maximum likelihood through the force EKF's innovations: ``itogen identify --method ml``.

The record is the raw encoders z and the commanded τ, in free motion (``identify`` refuses a
record with contact). The model is the one ``itogen force`` filters with, dq̇ = M⁻¹(τ + τ_ext
− f − N) dt + noise, z = q + noise, with no external torque: τ_ext starts at 0 with σ_f0 = σ_f
= 0 and stays there. Its innovations ν_k = z_k − q̂⁻_k with covariances S_k give the exact
Gaussian likelihood of the record (Schweppe 1965), −log L(p, σ) = Σ_k ½ (νᵀS⁻¹ν + log det
2πS), as Chapter 6 uses it for the slave's gains. It is maximised over the standard
parameters p (through the same consistent parametrisation as ``--method consistent``) and the
noise levels σ_q and σ_w:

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

Why no τ_ext: a filter that estimates τ_ext (even as a constant, σ_f ≈ 0 with a prior) takes up
every torque that is nearly constant over the record — the offsets f_o, and the near-constant
part of g(q) about the record's posture — and the likelihood no longer sees it. Measured, with
τ_ext states (σ_f = 1e-6, σ_f0 = 1): the ml URDF's gravity on UR5's joint 2 was off by a
near-constant −0.36 N·m, all of the gap between its force estimate and the exact URDF's, and
f_o could not be fitted at all. Without them, a constant torque is the parameters' to explain
(f_o's, when ``identify`` fits them).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from itogen.runtime.core.threads import spread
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
#: Where the noise fit starts on the first iteration. No τ_ext (σ_f = σ_f0 = 0; the module's
#: docstring): the record is free motion, and a random walk would take up the model's error
#: that the parameters are to explain (σ_w and σ_f are then all but interchangeable, and the
#: fit wanders between them).
START = NoiseLevels(sigma_q=1e-4, sigma_w=1e-2, sigma_f=0.0, sigma_f0=0.0)


@dataclass(frozen=True)
class FilterModel:
    """What the likelihood needs of the arm's generated code: the force observer's ``step``
    and ``chunked`` likelihood (``gen.fast`` callables), and ``theta_of(p)`` → (θ, f_c, f_o)
    of standard parameters p. ``spares``: more chunked likelihoods, each with its own buffers,
    on which other threads evaluate −log L at other points at the same time (the compiled
    call releases the GIL)."""

    step: Callable
    chunked: Callable
    theta_of: Callable
    spares: tuple = ()

    @classmethod
    def of(cls, gen, model, threads: int | None = None) -> FilterModel:
        """The filter of ``gen`` (loaded generated code whose θ is ``model``'s tree's), with a
        spare likelihood per core beyond the first (``threads``: how many in all)."""
        from itogen.runtime.force.run import spare_likelihoods
        from itogen.runtime.identification.urdf_parameters import theta_of

        spares = (spare_likelihoods(gen) if threads is None
                  else tuple(gen.fast("force_filter_nll", fresh=True)
                             for _ in range(threads - 1)))
        return cls(step=gen.fast("force_observer_step"), chunked=gen.fast("force_filter_nll"),
                   theta_of=lambda p: theta_of(model, p), spares=spares)


def likelihoods(fm: FilterModel, points, z, tau, dt: float, levels: NoiseLevels,
                windows=None) -> list[float]:
    """−log L at each of ``points`` (inf where a point is not a real arm or the filter breaks
    down), spread over ``fm``'s likelihoods, one thread each: the same numbers as one at a
    time, in the points' order. Each point's θ is found here, on the calling thread: only the
    compiled calls run on the others, because CasADi releases the GIL and its DM and symbolic
    operations are not thread-safe (a DM built on two threads at once corrupted the heap)."""
    prepared = []
    for p in points:
        try:
            prepared.append(_inputs(fm, p, tau))
        except ValueError:                      # a body that is no longer real
            prepared.append(None)

    def one(kernel, inputs):
        if inputs is None:
            return np.inf
        value = _summed(kernel, inputs, z, dt, levels, windows)
        return value if np.isfinite(value) else np.inf

    return spread((fm.chunked, *fm.spares), one, prepared)


def _inputs(fm: FilterModel, p, tau):
    theta, coulomb, offset = fm.theta_of(p)
    return theta, coulomb, tau - offset


def _summed(chunked, inputs, z, dt: float, levels: NoiseLevels, windows) -> float:
    """−log L summed over ``windows`` by the compiled ``chunked``, at :func:`_inputs`."""
    theta, coulomb, tau_eff = inputs
    parts = [slice(None)] if windows is None else windows
    return sum(filter_nll(chunked, z[w], tau_eff[w], dt=dt, theta=theta, levels=levels,
                          coulomb=coulomb) for w in parts)


def negative_log_likelihood(fm: FilterModel, p, z, tau, dt: float, levels: NoiseLevels,
                            windows=None) -> float:
    """−log L of the record at p and the levels (the generated chunked sum)."""
    return _summed(fm.chunked, _inputs(fm, p, tau), z, dt, levels, windows)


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
    x_start, P_start = start_state(z, levels, n)          # where the filter starts
    x_prior = np.vstack([x_start[None], x_next[:-1]])
    P_prior = np.concatenate([P_start[None], kept["P_next"][:-1]])
    S = P_prior[:, :n, :n] + levels.sigma_q ** 2 * np.eye(n)
    gain = np.linalg.solve(S, P_prior[:, :, :n].transpose(0, 2, 1)).transpose(0, 2, 1)
    Phi = kept["Phi"]
    # s_{k+1} = Φ_k (s_k − K_k s_k[:n]) + G_k = T_k s_k + G_k
    T = Phi.copy()
    T[:, :, :n] -= Phi @ gain
    G = -Phi[:, :, 2 * n:] @ W
    G[:, 2 * n:] = 0.0
    s, J = np.zeros((3 * n, len(free))), np.empty((K, n, len(free)))
    for k in range(K):
        J[k] = -s[:n]
        s = T[k] @ s + G[k]
    L = np.linalg.cholesky(S[1:])
    A = np.linalg.solve(L, J[1:])
    nu = z[1:] - x_prior[1:, :n]
    b = np.linalg.solve(L, (J[1:] @ p[free] - nu)[..., None])[..., 0]
    return A.reshape(-1, len(free)), b.reshape(-1), run["nll"]


def fit_levels(fm: FilterModel, p, z, tau, dt: float, start: NoiseLevels, windows):
    """The maximum-likelihood σ_q and σ_w at p (σ_f held as ``start`` has it), with their
    CRLB."""
    theta, coulomb, tau_eff = _inputs(fm, p, tau)
    return estimate_noise(fm.step, z, tau_eff, dt=dt, theta=theta, start=start,
                          fit=("sigma_q", "sigma_w"), coulomb=coulomb,
                          chunked=fm.chunked, windows=windows, spares=fm.spares)


def maximum_likelihood(fm: FilterModel, regressor, p0, z, tau, dt: float, *, free,
                       solve, valid, base, windows=None, likelihood_windows=None,
                       progress=None) -> dict:
    """Gauss–Newton on p (the module's docstring), the levels refitted after each step.

    ``free``: the columns of p that move; ``solve(A, b, p) → p'``: the consistent least
    squares of one step over those columns (the others kept); ``valid(p)``: whether p is a
    real arm (a step longer than Gauss–Newton's, tried because its steps fall short where the
    filter's gains move with p, is taken only then); ``base``: the base parameters'
    :class:`~symbolic.identification.base_parameters.BaseParameters`, through which alone p
    acts on the arm (the gradient is differenced along them). Returns ``p``, ``levels``, ``log_std``
    (the levels' CRLB), ``A`` (the final whitened Jacobian, for the CRLB of p), ``history``
    (−log L before each step) and ``steps`` (the step length taken, per step). ``windows``:
    the slices the levels are fitted on; ``likelihood_windows``: those the parameters' −log L
    sums (None: the whole record)."""
    free = np.asarray(free, int)
    p = np.asarray(p0, float).copy()
    found = fit_levels(fm, p, z, tau, dt, START, windows)
    levels, history, steps = found["levels"], [], []
    # what it cost, in filter runs over the record's likelihood windows (machine-independent)
    cost = {"likelihoods": 0, "sensitivity_runs": 0, "noise_fit_likelihoods": found["evaluations"],
            "likelihood_samples": sum(len(range(len(z))[w]) for w in
                                      (likelihood_windows or [slice(None)])),
            "noise_fit_samples": sum(len(range(len(z))[w]) for w in (windows or [slice(None)]))}

    def nll_all(candidates):
        candidates = list(candidates)
        cost["likelihoods"] += len(candidates)
        return likelihoods(fm, candidates, z, tau, dt, levels, likelihood_windows)

    def falls(direction, lengths):
        """The first of ``lengths`` along ``direction`` at which −log L falls below nll, and
        its value ((inf, 0) if none): as many tried at once as there are threads."""
        batch = 1 + len(fm.spares)
        for i in range(0, len(lengths), batch):
            tried = lengths[i:i + batch]
            for a, value in zip(tried, nll_all(p + a * direction for a in tried)):
                if value < nll:
                    return value, a
        return np.inf, 0.0

    def rows():
        cost["sensitivity_runs"] += 1
        return innovation_rows(fm, regressor, p, z, tau, dt, levels, free, likelihood_windows)

    halved = [2.0 ** -k for k in range(1, HALVINGS + 1)]

    for it in range(ITERATIONS):
        A, b, nll = rows()
        history.append(nll)
        if progress is not None:
            progress(it, nll)
        direction = solve(A, b, p) - p
        lengths = [a for a in LENGTHS if a == 1.0 or valid(p + a * direction)]
        best, length = min(zip(nll_all(p + a * direction for a in lengths), lengths))
        if not best < nll:
            best, length = falls(direction, halved)      # convex: still a real arm
        if not best < nll:
            steps.append(0.0)
            break
        p, settled = p + length * direction, nll - best < TOLERANCE * abs(nll)
        steps.append(length)
        found = fit_levels(fm, p, z, tau, dt, levels, windows)
        levels = found["levels"]
        cost["noise_fit_likelihoods"] += found["evaluations"]
        if settled:
            break
    A, b, nll = rows()
    scoring = 0
    for _ in range(SCORING):
        gradient = gradient_of(nll_all, p, nll, A, free, base)
        F = A.T @ A
        step = np.linalg.lstsq(F, gradient, rcond=1e-12)[0]
        if 0.5 * gradient @ step < SCORING_TOLERANCE:   # the predicted fall of −log L
            break
        # the same quadratic model, ‖A dp + c‖²/2 with Aᵀc = g, in the consistent solve
        direction = solve(A, A @ p[free] - A @ step, p) - p
        best, length = falls(direction, [1.0, *halved])
        if not best < nll:
            break
        p, scoring = p + length * direction, scoring + 1
        A, b, nll = rows()
    history.append(nll)
    return {"p": p, "levels": levels, "log_std": found["log_std"], "A": A,
            "history": history, "steps": steps, "iterations": len(steps),
            "scoring_steps": scoring, "cost": cost}


def gradient_of(nll_all, p, nll, A, free, base) -> np.ndarray:
    """∂(−log L)/∂p over the free columns. The arm's M and N depend on p only through the
    base parameters β = K p, so −log L does too, and ∂/∂p = Kᵀ ∂/∂β. Each ∂/∂β_i is a
    forward difference of the exact likelihood along β_i's own standard column (K has a 1
    there and 0 in the others' rows), a step of a tenth of its CRLB σ (from the Fisher
    information of the β the record sees); the β it does not see have no gradient."""
    free = np.asarray(free)
    position = {k: i for i, k in enumerate(free)}
    rows = [i for i, k in enumerate(base.independent) if k in position]
    K = base.matrix()[np.ix_(rows, free)]
    columns = [position[base.independent[i]] for i in rows]
    F = A[:, columns].T @ A[:, columns]                    # = the information of those β
    sigma = np.sqrt(np.clip(np.diag(np.linalg.pinv(F, rcond=1e-12)), 0, None))
    seen = np.flatnonzero(np.diag(F) > 1e-12 * np.diag(F).max())
    steps = [0.1 * sigma[j] if sigma[j] > 0 else 1e-6 for j in seen]

    def moved(j, h):
        e = np.zeros_like(p)
        e[free[columns[j]]] = h
        return p + e

    ahead = nll_all(moved(j, h) for j, h in zip(seen, steps))
    behind = [k for k, value in enumerate(ahead) if not np.isfinite(value)]
    back = nll_all(moved(seen[k], -steps[k]) for k in behind)
    g = np.zeros(len(rows))
    for k, (j, h) in enumerate(zip(seen, steps)):
        g[j] = (ahead[k] - nll) / h
    for k, value in zip(behind, back):                     # at the edge of real bodies
        g[seen[k]] = (nll - value) / steps[k]
    return K.T @ g


def crlb(A: np.ndarray, columns) -> np.ndarray:
    """Cov of the parameters at ``columns`` of A (the whitened innovations' Jacobian): the
    inverse of their Fisher information AᵀA."""
    B = A[:, list(columns)]
    return np.linalg.pinv(B.T @ B)
