"""Exciting trajectories: a periodic finite Fourier series per joint, chosen for the information
it gives about the base parameters (Swevers, Ganseman, Tükel, De Schutter & Van Brussel 1997).

Joint j follows, with ω_f = 2π/T the base frequency and L harmonics (Swevers et al.'s form),

    q_j(t) = q_j0 + Σ_l (a_jl sin(ω_f l t) + b_jl cos(ω_f l t))/(ω_f l),

periodic in T, so q̇_j = Σ_l (a_jl cos(ω_f l t) − b_jl sin(ω_f l t)) and
q̈_j = −Σ_l ω_f l (a_jl sin(ω_f l t) + b_jl cos(ω_f l t)). At rest at t = 0 (and t = T) means
Σ_l a_jl = 0 and Σ_l l b_jl = 0; it starts at q_j(0) = q_j0 + Σ_l b_jl/(ω_f l).

:func:`excitation_nlp` states the design as an NLP for IPOPT, within the position, velocity and
effort limits with margins, at rest at both ends, for one of two criteria on the base
parameters' information F = Σ_k Y_b(t_k)ᵀ Y_b(t_k) over the samples t_k of one period:

- ``scaled-d`` (the default): maximise log det of F with its columns scaled to unit diagonal,
  log det F − Σ_i log F_ii, the log det of the regressor's columns' correlation matrix. It is
  ≤ 0, and 0 only for orthogonal columns: the condition number the design is judged by (of the
  stacked regressor with its columns scaled to norm 1) is 1 there. Unlike cond itself it is
  smooth, and it does not depend on the parameters' units.
- ``d``: maximise log det F (D-optimal; its optimum does not depend on the units either). It
  also rewards large columns, so that its scaled condition number is not always the lower.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from itogen.symbolic.dynamics.linalg import ldl_factor


@dataclass(frozen=True)
class FourierSeries:
    """The series' shape: ``n`` joints, ``harmonics`` L, period ``period`` T [s]. The decision
    vector x is (a row-major n × L, then b n × L)."""

    n: int
    harmonics: int
    period: float

    def __post_init__(self):
        if self.n < 1 or self.harmonics < 1 or not self.period > 0:
            raise ValueError(f"n and harmonics must be ≥ 1 and period > 0 [s], got n={self.n}, "
                             f"harmonics={self.harmonics}, period={self.period}")

    @property
    def size(self) -> int:
        """len(x)."""
        return 2 * self.n * self.harmonics

    def split(self, x):
        """(a, b), each n × L, of a decision vector x (SX or numeric)."""
        nl = self.n * self.harmonics
        a, b = x[:nl], x[nl:2 * nl]
        if isinstance(x, np.ndarray):
            return a.reshape(self.n, self.harmonics), b.reshape(self.n, self.harmonics)
        return (ca.reshape(a, self.harmonics, self.n).T, ca.reshape(b, self.harmonics, self.n).T)

    def function(self) -> ca.Function:
        """``fourier(x, q0, t) → (q, q̇, q̈)`` at one time t."""
        x, q0, t = ca.SX.sym("x", self.size), ca.SX.sym("q0", self.n), ca.SX.sym("t")
        a, b = self.split(x)
        w = 2 * np.pi / self.period
        q, qd, qdd = q0, ca.SX.zeros(self.n), ca.SX.zeros(self.n)
        for h in range(1, self.harmonics + 1):
            s, c, wl = ca.sin(w * h * t), ca.cos(w * h * t), w * h
            q = q + (a[:, h - 1] * s + b[:, h - 1] * c) / wl
            qd = qd + a[:, h - 1] * c - b[:, h - 1] * s
            qdd = qdd - wl * (a[:, h - 1] * s + b[:, h - 1] * c)
        return ca.Function("fourier", [x, q0, t], [q, qd, qdd], ["x", "q0", "t"],
                           ["q", "qdot", "qddot"])

    def rest(self, x):
        """The 2n rest constraints at t = 0 and T (= 0): Σ_l a_jl and Σ_l l b_jl."""
        a, b = self.split(x)
        weights = ca.DM(np.arange(1, self.harmonics + 1))
        return ca.vertcat(ca.sum2(a), b @ weights)


@dataclass(frozen=True)
class Limits:
    """Per joint of q: position [lower, upper], speed and effort (None: no limit), and the
    fraction of each range kept free as a margin."""

    lower: Sequence[float]
    upper: Sequence[float]
    velocity: Sequence[float | None]
    effort: Sequence[float | None]
    margin: float = 0.1


#: The design criteria :func:`excitation_nlp` knows (the module's docstring says what they are).
CRITERIA = ("scaled-d", "d")


def information_log_det(Y_b_samples, criterion: str = "d") -> ca.SX:
    """log det F of F = Σ_k Y_kᵀ Y_k of SX blocks Y_k (n × r), by LDLᵀ (positive definite when
    the samples excite every base parameter); ``scaled-d``: less Σ_i log F_ii, the log det of
    F scaled to unit diagonal."""
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    r = Y_b_samples[0].shape[1]
    F = sum((Y.T @ Y for Y in Y_b_samples), ca.SX.zeros(r, r))
    _, D = ldl_factor(F)
    log_det = sum((ca.log(d) for d in D), ca.SX(0))
    if criterion == "d":
        return log_det
    return log_det - sum((ca.log(F[i, i]) for i in range(r)), ca.SX(0))


def excitation_nlp(series: FourierSeries, q0: Sequence[float], base_regressor: ca.Function,
                   torque: ca.Function, limits: Limits, samples: int,
                   criterion: str = "scaled-d") -> tuple[dict, dict]:
    """The NLP ``({"x", "f", "g"}, bounds)`` of the design for ``criterion`` (:data:`CRITERIA`).

    ``base_regressor(q, q̇, q̈) → Y_b`` (n × r) and ``torque(q, q̇, q̈) → τ`` (the model's, for
    the effort limits) are CasADi Functions; ``samples`` times t_k = kT/K (k < K) cover one
    period. The bounds are ``lbg``, ``ubg`` (positions, speeds, efforts at each sample with the
    margins, then the rest constraints = 0); ``f`` is −log det of the information, scaled to
    unit diagonal for ``scaled-d`` (:func:`information_log_det`).
    """
    n, fourier = series.n, series.function()
    x = ca.SX.sym("x", series.size)
    lower, upper = np.asarray(limits.lower, float), np.asarray(limits.upper, float)
    span, m = upper - lower, limits.margin
    blocks, g, lbg, ubg = [], [], [], []
    for k in range(samples):
        q, qd, qdd = fourier(x, ca.DM(q0), k * series.period / samples)
        blocks.append(base_regressor(q, qd, qdd))
        g.append(q)
        lbg += list(lower + m * span)
        ubg += list(upper - m * span)
        for values, rate in ((limits.velocity, qd), (limits.effort, torque(q, qd, qdd))):
            for j in range(n):
                if values[j] is not None:
                    g.append(rate[j])
                    lbg.append(-(1 - m) * values[j])
                    ubg.append((1 - m) * values[j])
    g.append(series.rest(x))
    lbg += [0.0] * 2 * n
    ubg += [0.0] * 2 * n
    problem = {"x": x, "f": -information_log_det(blocks, criterion), "g": ca.vertcat(*g)}
    return problem, {"lbg": np.array(lbg), "ubg": np.array(ubg)}


def condition_number(W_b: np.ndarray) -> float:
    """cond(W_b) with its columns scaled to norm 1 (so that units do not count), the figure
    Swevers et al. report."""
    W = np.asarray(W_b, float)
    return float(np.linalg.cond(W / np.linalg.norm(W, axis=0)))
