"""τ_ext over a record: the force observer run over it, the smoother after it, and the noise
levels estimated by maximum likelihood from its innovations (Schweppe 1965), with their CRLB.

Numerics only: ``step`` is the force observer's step Function called by port name (the
generated ``force_observer_step``, or its in-memory twin), as
``step(z=…, tau=…, x_hat=…, P=…, dt=…, r_var=…, sigma_w=…, sigma_a=…, sigma_f=…, rate=…,
theta=…)``.
"""

from __future__ import annotations

import itertools
import threading
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.optimize

from itogen.runtime.core.threads import spread
from itogen.runtime.force.smoother import rts

#: The record of a filter run that a smoother takes.
KEPT = ("x_post", "P_post", "x_next", "P_next", "Phi")


#: The smoothing velocity v_ε [rad/s] of the joints' dry friction f_c tanh(q̇/v_ε) where it
#: is not fitted: below a hundredth of the joint speeds of a tracking task, and not so small
#: that a noisy velocity estimate flips the friction's sign sample to sample. (On MuJoCo's
#: xArm7 record, whose frictionloss is a soft constraint, the likelihood prefers 0.05.)
V_EPS = 1e-2


@dataclass(frozen=True)
class NoiseLevels:
    """σ_q [rad] (encoders), σ_w [N·m·s^½] (torque noise, the same on every joint), σ_f
    [N·m·s^-½] (τ_ext's random walk: one number for every joint, or one per joint), σ_a
    [rad·s^-1.5]; v_ε [rad/s], the smoothing velocity of the joints' dry friction (the
    model's, fitted with the noise where the robot declares a friction); and σ_f0 [N·m],
    τ_ext's σ at the first sample (0 with σ_f = 0: the model without an external torque, as
    the likelihood of a free-motion record uses it; one per unknown, where a contact link's
    model error torques start at 0); σ_m [N·m·s^-½], the random walk of a contact link's
    model error torque at each joint (None: the unknown has none)."""

    sigma_q: float
    sigma_w: float
    sigma_f: float | tuple[float, ...]
    sigma_a: float = 0.0
    v_eps: float = V_EPS
    sigma_f0: float | tuple[float, ...] = 1.0
    sigma_m: float | None = None

    def as_dict(self) -> dict:
        f = self.sigma_f
        return {"sigma_q": self.sigma_q, "sigma_w": self.sigma_w,
                "sigma_f": list(f) if isinstance(f, tuple) else f, "sigma_a": self.sigma_a,
                "v_eps": self.v_eps, "sigma_f0": (list(self.sigma_f0)
                                                   if isinstance(self.sigma_f0, tuple)
                                                   else self.sigma_f0)} | (
            {} if self.sigma_m is None else {"sigma_m": self.sigma_m})


def friction_inputs(coulomb, n: int, v_eps: float = V_EPS) -> dict:
    """The generated steps' ``coulomb`` (f_c per joint [N·m]; None: no dry friction) and
    ``v_eps`` inputs."""
    return {"coulomb": np.zeros(n) if coulomb is None else np.asarray(coulomb, float),
            "v_eps": v_eps}


def start_state(z, levels: NoiseLevels, n: int, m: int | None = None):
    """x̂ and P at the first sample: q from the encoders, q̇ unknown (variance 1), the unknown
    force (τ_ext, or the force at a point: the last m − 2n entries; m = 3n by default) 0 with
    variance σ_f0²."""
    m = 3 * n if m is None else m
    start = np.broadcast_to(np.asarray(levels.sigma_f0, float), (m - 2 * n,)) ** 2
    return np.r_[z[0], np.zeros(m - n)], np.diag(np.r_[[levels.sigma_q ** 2] * n, [1.0] * n,
                                                       start])


def state_size(step) -> int:
    """The size of the filter's state x̂ (a step's, or its likelihood's, port ``x_hat``; the
    fast call's or a CasADi Function's)."""
    if isinstance(step, ca.Function):
        return int(step.size1_in("x_hat"))
    return int(dict(zip(step.in_names, step.in_shapes))["x_hat"][0])


def _shared(levels: NoiseLevels, n: int, dt: float, theta, rate, coulomb, *,
            k: int | None = None, extra: dict | None = None) -> dict:
    """The step's inputs that every sample shares (``k``: the unknown force's size, n by
    default; ``extra``: more ports, such as the contact point)."""
    k = n if k is None else k
    return {**friction_inputs(coulomb, n, levels.v_eps), "dt": dt,
            "r_var": levels.sigma_q ** 2, "sigma_w": levels.sigma_w * np.eye(n),
            "sigma_a": levels.sigma_a, "sigma_f": _intensities(levels, n, k),
            "rate": np.zeros(k) if rate is None else np.asarray(rate, float), "theta": theta,
            **(extra or {})}


def _intensities(levels: NoiseLevels, n: int, k: int) -> np.ndarray:
    """The step's ``sigma_f`` port: σ_f of each of the k unknowns, or, with σ_m, σ_f of the
    force's k − n and σ_m of the n model error torques after them."""
    if levels.sigma_m is None:
        return np.full(k, levels.sigma_f)
    return np.r_[np.broadcast_to(np.asarray(levels.sigma_f, float), (k - n,)),
                 np.full(n, levels.sigma_m)]


def filter_nll(chunked, z, tau, *, dt: float, theta, levels: NoiseLevels, rate=None,
               coulomb=None, extra=None) -> float:
    """The innovations' negative log-likelihood of a record, as :func:`run_filter` sums it, by
    the generated ``force_filter_nll`` (``chunked``: a chunk of samples per call; the last
    chunk padded with the last sample at weight 0)."""
    z, tau = np.asarray(z, float), np.asarray(tau, float)
    samples, n = z.shape
    chunk = int(dict(zip(chunked.in_names, chunked.in_shapes))["weight"][1])
    m = state_size(chunked)
    x, P = start_state(z, levels, n, m)
    shared, total = _shared(levels, n, dt, theta, rate, coulomb, k=m - 2 * n, extra=extra), 0.0
    for begin in range(0, samples, chunk):
        k = np.arange(begin, begin + chunk)
        weight = ((k > 0) & (k < samples)).astype(float)   # the first has no prediction
        k = np.minimum(k, samples - 1)
        out = chunked(x_hat=x, P=P, z=z[k].T, tau=tau[k].T, weight=weight, **shared)
        total += float(np.sum(out["nll"]))
        x, P = out["x_all"][:, -1], out["P_all"][:, -m:]
    return total


def innovation_nll(nu, S) -> float:
    """−log N(ν; 0, S) of one innovation."""
    c = np.linalg.cholesky(S)
    w = np.linalg.solve(c, nu)
    return np.log(np.diag(c)).sum() + 0.5 * w @ w + 0.5 * len(nu) * np.log(2 * np.pi)


def run_filter(step, z, tau, *, dt: float, theta, levels: NoiseLevels, rate=None,
               coulomb=None, keep: bool = False, extra=None) -> dict:
    """The force observer over a record (rows: samples; z the encoder positions, τ the
    commanded torques). Returns, after each sample's update, ``tau_ext`` (the unknown force:
    τ_ext, or the force at a point with a contact link's step), its covariance ``cov``
    (N × k × k) and ``sigma``, the estimates ``q`` and ``qdot``; the innovations' negative
    log-likelihood ``nll``; and, with ``keep``, the arrays of :data:`KEPT`. ``extra``: the
    step's ports beyond the joint force EKF's (a contact link's ``point``)."""
    z, tau = np.asarray(z, float), np.asarray(tau, float)
    samples, n = z.shape
    m = state_size(step)
    x, P = start_state(z, levels, n, m)
    fixed = _shared(levels, n, dt, theta, rate, coulomb, k=m - 2 * n, extra=extra)
    kept = {key: np.empty((samples, m) if key.startswith("x") else (samples, m, m))
            for key in KEPT} if keep else None
    state, cov, nll = np.empty((samples, m)), np.empty((samples, m - 2 * n, m - 2 * n)), 0.0
    for k in range(samples):
        out = step(z=z[k], tau=tau[k], x_hat=x, P=P, **fixed)
        post, P_post = np.asarray(out["x_post"]).ravel(), np.asarray(out["P_post"])
        state[k], cov[k] = post, P_post[2 * n:, 2 * n:]
        if k:                                    # the first sample has no prediction
            nu, S = np.asarray(out["nu"]).ravel(), np.asarray(out["S"])
            nll += innovation_nll(nu, S)
        x, P = np.asarray(out["x_next"]).ravel(), np.asarray(out["P_next"])
        if keep:
            for key in KEPT:
                kept[key][k] = np.asarray(out[key]).reshape(kept[key].shape[1:])
    result = {"tau_ext": state[:, 2 * n:], "cov": cov,
              "sigma": np.sqrt(np.diagonal(cov, axis1=1, axis2=2)), "q": state[:, :n],
              "qdot": state[:, n:2 * n], "nll": float(nll)}
    if keep:
        result["kept"] = kept
    return result


def smooth(run: dict, n: int) -> tuple[np.ndarray, np.ndarray]:
    """τ̂_ext and its σ from the RTS smoother over a :func:`run_filter` run made with ``keep``."""
    tau_ext, sigma, _ = smooth_with_covariance(run, n)
    return tau_ext, sigma


def smooth_with_covariance(run: dict, n: int):
    """``(τ̂_ext, σ, cov)`` from the RTS smoother over a run made with ``keep``."""
    kept = run["kept"]
    x_s, P_s = rts(kept["x_post"], kept["P_post"], kept["x_next"], kept["P_next"], kept["Phi"])
    cov = P_s[:, 2 * n:, 2 * n:]
    return x_s[:, 2 * n:], np.sqrt(np.diagonal(cov, axis1=1, axis2=2)), cov


#: The noise levels :func:`estimate_noise` can fit, by their NoiseLevels field.
FITTABLE = ("sigma_q", "sigma_w", "sigma_f", "v_eps", "sigma_m")
#: How far (in log σ) the fit may move a level from its start: e^±18 ≈ 10^±8, beyond which a
#: level is taken as not informed by the record (driven to 0 or ∞) and gets no CRLB.
LOG_RANGE = 18.0
#: The central-difference step in log σ of the CRLB's Hessian.
HESSIAN_STEP = 0.05
#: The likelihood's stand-in where the filter gives no finite value.
NOT_FINITE = 1e300
#: Whether this SciPy's L-BFGS-B takes ``workers`` (1.16 on), to difference its gradient on
#: every core.
WORKERS_OPTION = tuple(int(v) for v in scipy.__version__.split(".")[:2]) >= (1, 16)


def estimate_noise(step, z, tau, *, dt: float, theta, start: NoiseLevels,
                   fit=("sigma_w", "sigma_f"), rate=None, coulomb=None, chunked=None,
                   windows=None, spares=(), extra=None) -> dict:
    """The maximum-likelihood noise levels of a record: the innovations' negative
    log-likelihood minimised over log σ of the ``fit`` levels (L-BFGS-B from ``start``, the
    gradient by differences), and their CRLB from its curvature there (a central-difference
    Hessian in log σ). σ_f is fitted per joint: a contact loads the joints by its lever arms,
    a shoulder by tens of N·m where a wrist sees a fraction of one. ``chunked``: the generated
    ``force_filter_nll``, which sums the likelihood in C a chunk of samples per call (else
    ``step`` is called sample by sample from Python). ``windows``: slices of the record whose
    likelihoods (each filter started afresh) are summed, in place of the whole record;
    ``spares``: more ``chunked`` callables, on which the windows run on threads at once.

    Returns ``levels`` (a NoiseLevels), ``log_std`` (the CRLB std of each fitted log σ, i.e.
    its relative std; a list for σ_f), ``nll`` and ``evaluations``."""
    unknown = [name for name in fit if name not in FITTABLE]
    if unknown:
        raise ValueError(f"cannot fit {unknown}; fit some of {FITTABLE}")
    z, tau = np.asarray(z, float), np.asarray(tau, float)
    n = z.shape[1]
    base = {name: getattr(start, name) for name in ("sigma_q", "sigma_w", "sigma_f",
                                                     "sigma_a", "v_eps", "sigma_f0", "sigma_m")}
    k = state_size(step) - 2 * n                      # the unknown's size
    k -= 0 if start.sigma_m is None else n            # less the model error torques
    sizes = {name: k if name == "sigma_f" else 1 for name in fit}
    x0 = np.log(np.concatenate([np.broadcast_to(base[name], (sizes[name],)) for name in fit]))

    def levels(logs):
        values, k = {}, 0
        for name in fit:
            part = np.exp(logs[k:k + sizes[name]])
            values[name] = tuple(float(v) for v in part) if name == "sigma_f" else float(part[0])
            k += sizes[name]
        return NoiseLevels(**(base | values))

    parts = [slice(None)] if windows is None else list(windows)

    def one(kernel, window, logs):
        lv = levels(logs)
        if chunked is not None:
            return filter_nll(kernel, z[window], tau[window], dt=dt, theta=theta, levels=lv,
                              rate=rate, coulomb=coulomb, extra=extra)
        return run_filter(step, z[window], tau[window], dt=dt, theta=theta, levels=lv,
                          rate=rate, coulomb=coulomb, extra=extra)["nll"]

    kernels = (chunked, *spares) if chunked is not None else (None,)
    samples = sum(len(range(len(z))[window]) for window in parts)
    best, stds, evaluations = maximum_likelihood(one, x0, kernels, parts, samples)
    log_std, k = {}, 0
    for name in fit:
        part = stds[k:k + sizes[name]]
        log_std[name] = part if name == "sigma_f" else part[0]
        k += sizes[name]
    return {"levels": levels(best.x), "log_std": log_std, "nll": float(best.fun),
            "evaluations": evaluations}


def maximum_likelihood(nll_on, x0, kernels, parts, samples: int, *, bounds=None,
                       ftol: float = 1e-12):
    """The minimum of −log L over log-levels from ``x0`` (L-BFGS-B, the gradient by
    differences), and the CRLB std of each log-level there (:func:`_crlb`).
    ``nll_on(kernel, window, logs)``: −log L of the record's slice ``window`` at ``logs``;
    the windows ``parts`` are summed, on threads, one per kernel of ``kernels`` at a time
    (the differences of the gradient and of the Hessian, a point per kernel, likewise).
    ``samples``: the windows' samples, which the objective is divided by (a first step the
    line search starts from well). ``bounds``: per log-level, by default ±:data:`LOG_RANGE`
    about its start; ``ftol``: L-BFGS-B's, on −log L per sample. Returns (the optimum, as
    SciPy's result; the stds; the evaluations)."""
    evaluations = itertools.count()
    own = threading.local()          # the kernel of a thread that evaluates a point of many

    def nll(logs):
        next(evaluations)
        mine = getattr(own, "kernel", None)
        value = (sum(nll_on(mine, window, logs) for window in parts) if mine is not None else
                 sum(spread(kernels, lambda kernel, window: nll_on(kernel, window, logs),
                            parts)))
        # Levels so far off that the filter breaks down (an innovation covariance that is no
        # longer positive in floating point, e.g. σ_q → 0): as unlikely as can be, so that
        # the line search steps back.
        return value if np.isfinite(value) else NOT_FINITE

    def many(fun, points):
        """``map(fun, points)``, a point per kernel at a time on its own thread (the
        differences of the gradient and of the CRLB's Hessian): the same numbers, in order."""
        def at(kernel, x):
            own.kernel = kernel
            try:
                return fun(x)
            finally:
                own.kernel = None
        return spread(kernels, at, points)

    bounds = [(v - LOG_RANGE, v + LOG_RANGE) for v in x0] if bounds is None else bounds
    # per sample, the likelihood's first step is of a size L-BFGS-B's line search starts from
    options = {"eps": 1e-5, "ftol": ftol, "gtol": 1e-7}
    if len(kernels) > 1 and WORKERS_OPTION:
        options["workers"] = many
    best = scipy.optimize.minimize(lambda logs: nll(logs) / samples, x0, method="L-BFGS-B",
                                   bounds=bounds, options=options)
    best.fun *= samples
    stds = _crlb(lambda points: many(nll, points), best.x, best.fun, bounds)
    return best, stds, next(evaluations)


def _crlb(nll_at, x, f0, bounds) -> list:
    """The CRLB std of each log σ at the optimum x: √diag of the inverse of the likelihood's
    central-difference Hessian (``nll_at(points)``: −log L at each point, all at once). A level
    the record does not inform — its likelihood flat, e.g. σ_w of a record without process
    noise, driven to its bound — has none (None), as has every level where the Hessian of the
    others is not positive definite (or is singular in floating point)."""
    h, m = HESSIAN_STEP, len(x)
    free = [i for i in range(m) if bounds[i][0] + h < x[i] < bounds[i][1] - h]
    H = np.empty((len(free), len(free)))
    pairs = [(a, b, i, j) for a, i in enumerate(free) for b, j in enumerate(free[a:], a)]
    points = []
    for _, _, i, j in pairs:
        ei, ej = np.eye(m)[i] * h, np.eye(m)[j] * h
        points += ([x + ei, x - ei] if i == j else
                   [x + ei + ej, x + ei - ej, x - ei + ej, x - ei - ej])
    values = iter(nll_at(points))
    for a, b, i, j in pairs:
        if i == j:
            plus, minus = next(values), next(values)
            H[a, a] = (plus - 2 * f0 + minus) / h ** 2
        else:
            pp, pm, mp, mm = (next(values) for _ in range(4))
            H[a, b] = H[b, a] = (pp - pm - mp + mm) / (4 * h * h)
    stds: list = [None] * m
    if not free or not np.all(np.abs(H) < NOT_FINITE / 10):
        return stds
    # a level the record does not inform at all (a contact force's component that no joint
    # feels) leaves H's row 0: it has none, the others theirs
    diag = np.abs(np.diag(H))
    informed = np.flatnonzero(diag > 1e-12 * diag.max())
    H = H[np.ix_(informed, informed)]
    eig = np.linalg.eigvalsh(H)
    if informed.size and eig.min() > 1e-12 * np.abs(eig).max():
        for a, v in zip(np.asarray(free)[informed], np.sqrt(np.diag(np.linalg.inv(H)))):
            stds[int(a)] = float(v)
    return stds
