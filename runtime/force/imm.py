"""The force EKF as an interacting multiple model (IMM; Blom & Bar-Shalom 1988) of two modes:
*free*, where the unknown force drifts slowly (σ_f × ``free_scale``), and *contact*, where it
changes fast (σ_f × ``contact_scale``: a touch, a release, a push that grows). A random walk of
one σ_f cannot be both quiet in free motion and quick at a touch; the IMM weighs the two modes'
filters by how well each predicted the encoders, sample by sample.

The modes switch as a Markov chain of mean dwell times ``free_dwell_s`` and
``contact_dwell_s``. Each sample:

1. each mode's filter takes the encoders (the generated step's update), and its innovation's
   likelihood Λ_j gives the mode probabilities μ_j ∝ Λ_j c_j (c: the predicted ones);
2. the estimate is the mixture Σ μ_j x̂_j, its covariance the mixture's;
3. each mode's filter restarts from the mixture of the posteriors weighted by the
   probabilities of switching into it, and predicts with its own σ_f, both modes from one
   linearisation at the mixture's mean: the step, its update skipped, from P = 0 there gives
   the mean, Φ and the noise Q_j, and x⁻ = f(x̂⁺) + Φ (x₀ − x̂⁺), P⁻ = Φ P₀ Φᵀ + Q_j.

The record's likelihood, Σ_k log Σ_j c_j Λ_j, is what the four levels are fitted by (the noise
levels σ_q, σ_w, σ_f and v_ε come from the one-mode fit before). The smoother and the fixed
lag run on the mixture's record (its posteriors, predictions and the modes' mean Φ): an
approximation of the IMM smoother that the record's truth scores.

Numerics only: ``step`` is the force observer's step (joints, or a contact link's), called by
position through its fast call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from itogen.runtime.force.ekf import (
    KEPT,
    NoiseLevels,
    _shared,
    innovation_nll,
    maximum_likelihood,
    start_state,
    state_size,
)
from itogen.runtime.force.imm_c import imm_library, new_filter, set_halves


@dataclass(frozen=True)
class Modes:
    """The IMM's two modes: σ_f × ``free_scale`` in free motion, × ``contact_scale`` in
    contact (σ_f: the one-mode fit's, per unknown; a contact link's model error torques keep
    σ_m in both), and the mean time [s] the arm stays in each before switching."""

    free_scale: float
    contact_scale: float
    free_dwell_s: float
    contact_dwell_s: float

    def as_dict(self) -> dict:
        return {"free_scale": self.free_scale, "contact_scale": self.contact_scale,
                "free_dwell_s": self.free_dwell_s, "contact_dwell_s": self.contact_dwell_s}

    def transitions(self, dt: float) -> np.ndarray:
        """p[i, j], the probability of mode j at the next sample from mode i now."""
        leave = np.array([dt / self.free_dwell_s, dt / self.contact_dwell_s])
        return np.array([[1 - leave[0], leave[0]], [leave[1], 1 - leave[1]]])

    def stationary(self) -> np.ndarray:
        """The modes' long-run probabilities: each one's share of the time."""
        dwell = np.array([self.free_dwell_s, self.contact_dwell_s])
        return dwell / dwell.sum()


#: Where the modes' fit starts: a free mode a third as lively as the one-mode σ_f, a contact
#: mode three times livelier, a contact lasting 50 ms on average, a second between them.
START_MODES = Modes(free_scale=1 / 3, contact_scale=3.0, free_dwell_s=1.0,
                    contact_dwell_s=0.05)


#: L-BFGS-B's tolerance on −log L per sample in the modes' fit: 10⁻⁹ of a per-sample value of
#: tens (a change of 10⁻⁴ over a record of 4 000 samples), where each evaluation runs the two
#: filters from Python.
FTOL = 1e-9


def bounds(dt: float) -> list[tuple[float, float]]:
    """The fit's bounds in log: the free mode at most as lively as the one-mode σ_f and the
    contact mode at least, each by up to 10³; a dwell from two samples to 100 s."""
    spread = np.log(1e3)
    return [(-spread, 0.0), (0.0, spread), (np.log(2 * dt), np.log(100.0)),
            (np.log(2 * dt), np.log(100.0))]


def mode_intensities(shared: dict, levels: NoiseLevels, n: int, modes: Modes) -> list:
    """The step's ``sigma_f`` port in each mode: the unknown force's σ_f scaled, a contact
    link's σ_m (the last n) kept."""
    base = np.asarray(shared["sigma_f"], float)
    scaled = slice(None) if levels.sigma_m is None else slice(0, len(base) - n)
    out = []
    for scale in (modes.free_scale, modes.contact_scale):
        sigma = base.copy()
        sigma[scaled] *= scale
        out.append(sigma)
    return out


class ImmFilter:
    """The two-mode filter over a record or a stream, a sample per :meth:`sample`."""

    def __init__(self, step, *, dt: float, theta, levels: NoiseLevels, modes: Modes,
                 rate=None, coulomb=None, extra=None):
        self._step, self.levels = step, levels
        self.m = state_size(step)
        n = self.n = int(dict(zip(step.in_names, step.in_shapes))["z"][0])
        shared = _shared(levels, n, dt, theta, rate, coulomb, k=self.m - 2 * n, extra=extra)
        self.shared = shared
        self.p, self.c0 = modes.transitions(dt), modes.stationary()
        at = {k: i for i, k in enumerate(step.in_names)}
        self._at, self._o = at, {k: i for i, k in enumerate(step.out_names)}
        base = [np.asfortranarray(np.asarray(shared[k], float)) if k in shared else None
                for k in step.in_names]
        self._args = []
        for sigma in mode_intensities(shared, levels, n, modes):
            args = list(base)
            args[at["sigma_f"]] = sigma
            self._args.append(args)
        self._skip = np.full(n, np.nan)           # the encoders of a prediction alone
        self._zero = np.zeros((self.m, self.m), order="F")
        self._x = None

    def sample(self, z, tau) -> dict:
        """The update with the encoders ``z`` and the prediction with the torque ``tau``.
        Both modes predict from one linearisation, at the mixture's mean x̂⁺ (their dynamics
        are one, only σ_f differs): x̂_j⁻ = f(x̂⁺) + Φ (x̂_j⁰ − x̂⁺) from mode j's mixed start
        x̂_j⁰, P_j⁻ = Φ P_j⁰ Φᵀ + Q_j, where a prediction of each mode from its own start would
        cost a second linearisation and change x̂_j⁻ only by the curvature of the dynamics over
        x̂_j⁰ − x̂⁺ (docs/force.md gives what it changed on the records).
        Returns the mixture's ``x_post`` and ``P_post``; its prediction as the smoother takes
        it: ``x_next`` the modes' predictions weighted by their probabilities c, ``Phi``, and
        ``P_next`` = Φ P⁺ Φᵀ + Σ_j c_j Q_j, Q_j the noise that mode j's prediction adds (the
        step's P⁻ from P = 0): the covariance of a one-mode model whose noise is the modes'
        mean, which is ≥ Φ P⁺ Φᵀ, so that the smoother's covariances stay positive (the
        mixture's own predicted covariance need not be);
        the contact mode's probability ``mu``; and ``nll``, −log of the encoders' likelihood
        (0 at the first sample, and where ``z`` is not finite)."""
        n, at, o = self.n, self._at, self._o
        first = self._x is None
        if first:
            x, P = start_state(np.asarray(z, float)[None], self.levels, n, self.m)
            self._x, self.c = [x, x.copy()], self.c0
            self._P = [np.asfortranarray(P), np.asfortranarray(P)]
        post, P_post, log_l = [], [], np.empty(2)
        for j, args in enumerate(self._args):
            args[at["z"]], args[at["tau"]] = z, tau
            args[at["x_hat"]], args[at["P"]] = self._x[j], self._P[j]
            out = self._step.call(tuple(args))
            post.append(out[o["x_post"]])
            P_post.append(out[o["P_post"]])
            nu = out[o["nu"]]                   # not finite: an encoder reading lost
            log_l[j] = -innovation_nll(nu, out[o["S"]]) if np.all(np.isfinite(nu)) else -np.inf
        nll = 0.0
        if first or not np.all(np.isfinite(log_l)):
            mu = self.c
        else:
            top = log_l.max()
            weights = self.c * np.exp(log_l - top)
            nll = -(top + np.log(weights.sum()))
            mu = weights / weights.sum()
        x_post, Pm = _mixture(mu, post, P_post)
        self.c = mu @ self.p
        # one linearisation for both modes, at the mixture's mean: the step from P = 0 gives
        # the prediction's mean, Φ and the noise Q_j it adds with mode j's σ_f
        Q = []
        for args in self._args:
            args[at["z"]], args[at["tau"]] = self._skip, tau
            args[at["x_hat"]], args[at["P"]] = x_post, self._zero
            out = self._step.call(tuple(args))
            Q.append(out[o["P_next"]])
        mean, Phi = out[o["x_next"]], out[o["Phi"]]
        x_next = []
        for j in range(2):
            x0, P0 = _mixture(self.p[:, j] * mu / self.c[j], post, P_post)
            x_next.append(mean + Phi @ (x0 - x_post))
            self._P[j] = np.asfortranarray(_symmetric(Phi @ P0 @ Phi.T + Q[j]))
        self._x = x_next
        x_mix = self.c[0] * x_next[0] + self.c[1] * x_next[1]
        P_mix = _symmetric(Phi @ Pm @ Phi.T + self.c[0] * Q[0] + self.c[1] * Q[1])
        return {"x_post": x_post, "P_post": Pm, "x_next": x_mix, "P_next": P_mix,
                "Phi": Phi, "mu": float(mu[1]), "nll": nll}

    def run_in_c(self, lib, z, tau, mu, kept, halves=None) -> float:
        """A record from its first sample by runtime/c/force_imm.c: ``mu`` and ``kept``'s
        arrays (as :func:`run_imm` makes them) written; returns −log L. ``halves``: the
        step's update and prediction generated apart, which it then calls instead."""
        import ctypes

        n, m = self.n, self.m
        x0, P0 = start_state(z[:1], self.levels, n, m)
        arrays = [np.ascontiguousarray(a, float) for a in (z, tau, x0, np.asfortranarray(P0))]
        keep = []
        imm = new_filter(lib, self._step, self.shared, [args[self._at["sigma_f"]]
                                                        for args in self._args],
                         self.p, self.c0, keep)
        try:
            if halves is not None:
                set_halves(lib, imm, halves, self.shared, keep)
            nll = ctypes.c_double()
            pointer = ctypes.c_void_p
            status = lib.itogen_imm_run(
                pointer(imm), *(pointer(a.ctypes.data) for a in arrays[2:]),
                ctypes.c_longlong(len(z)), pointer(arrays[0].ctypes.data),
                pointer(arrays[1].ctypes.data),
                ctypes.byref(nll), pointer(mu.ctypes.data),
                *(pointer(kept[key].ctypes.data) for key in KEPT))
        finally:
            lib.itogen_imm_free(imm)
        if status:
            raise RuntimeError(f"itogen_imm_run returned {status}")
        return float(nll.value)


def _symmetric(A):
    return (A + A.T) / 2


def _mixture(weights, means, covs):
    """The mean and covariance of the two-Gaussian mixture Σ w_j N(mean_j, cov_j): the
    spread of the means adds w₀ w₁ d dᵀ, d = mean₀ − mean₁."""
    w0, w1 = weights
    d = means[0] - means[1]
    return w0 * means[0] + w1 * means[1], w0 * covs[0] + w1 * covs[1] + (w0 * w1) * np.outer(d, d)


def run_imm(step, z, tau, *, dt: float, theta, levels: NoiseLevels, modes: Modes, rate=None,
            coulomb=None, keep: bool = False, extra=None, engine: str = "auto",
            halves=None) -> dict:
    """:func:`runtime.force.ekf.run_filter`'s record, from the two-mode filter: ``tau_ext``,
    ``cov``, ``sigma``, ``q``, ``qdot``, ``nll`` (and ``kept`` with ``keep``) of the
    mixture, and ``contact_probability``, the contact mode's at each sample. ``engine``:
    ``"c"`` (runtime/c/force_imm.c, the record's loop in C over the compiled step),
    ``"python"`` (:class:`ImmFilter`, sample by sample), or ``"auto"``: C where the step is
    compiled and a compiler is found. ``halves``: the step's update and prediction generated
    apart (:func:`step_halves`), which the C loop calls instead of the step."""
    if engine not in ("auto", "c", "python"):
        raise ValueError(f"engine is auto, c or python, not {engine!r}")
    z, tau = np.asarray(z, float), np.asarray(tau, float)
    imm = ImmFilter(step, dt=dt, theta=theta, levels=levels, modes=modes, rate=rate,
                    coulomb=coulomb, extra=extra)
    samples, n, m = len(z), imm.n, imm.m
    kept = {key: np.empty((samples, m) if key.startswith("x") else (samples, m, m))
            for key in KEPT}
    mu = np.empty(samples)
    library = imm_library() if engine != "python" and hasattr(step, "address") else None
    if library is None and engine == "c":
        raise ValueError("engine c needs the compiled step and a C compiler")
    if library is not None:
        nll = imm.run_in_c(library, z, tau, mu, kept, halves)
    else:
        nll = 0.0
        for k in range(samples):
            out = imm.sample(z[k], tau[k])
            for key in KEPT:
                kept[key][k] = out[key]
            mu[k], nll = out["mu"], nll + out["nll"]
    cov = kept["P_post"][:, 2 * n:, 2 * n:]
    result = {"tau_ext": kept["x_post"][:, 2 * n:], "cov": cov,
              "sigma": np.sqrt(np.diagonal(cov, axis1=1, axis2=2)),
              "q": kept["x_post"][:, :n], "qdot": kept["x_post"][:, n:2 * n], "nll": nll,
              "contact_probability": mu}
    if keep:
        result["kept"] = kept
    return result


def estimate_modes(steps, z, tau, *, dt: float, theta, levels: NoiseLevels, coulomb=None,
                   windows=None, start: Modes = START_MODES, extra=None, halves=None) -> dict:
    """The modes' maximum-likelihood levels (:class:`Modes`) over the record's ``windows``
    (each filter started afresh), the noise levels held at ``levels``. ``steps``: a step per
    thread; ``halves``: as :func:`run_imm` takes them (the C loop's, shared by the threads).
    Returns ``modes``, ``log_std`` (the CRLB std of each fitted log-level, by name), ``nll``
    and ``evaluations``."""
    z, tau = np.asarray(z, float), np.asarray(tau, float)
    parts = [slice(None)] if windows is None else list(windows)
    names = list(start.as_dict())

    def modes_at(logs) -> Modes:
        return Modes(*(float(v) for v in np.exp(logs)))

    def one(step, window, logs):
        return run_imm(step, z[window], tau[window], dt=dt, theta=theta, levels=levels,
                       modes=modes_at(logs), coulomb=coulomb, extra=extra,
                       halves=halves)["nll"]

    x0 = np.log([getattr(start, name) for name in names])
    samples = sum(len(range(len(z))[window]) for window in parts)
    best, stds, evaluations = maximum_likelihood(one, x0, tuple(steps), parts, samples,
                                                 bounds=bounds(dt), ftol=FTOL)
    return {"modes": modes_at(best.x), "log_std": dict(zip(names, stds)),
            "nll": float(best.fun), "evaluations": evaluations}
