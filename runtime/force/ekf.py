"""τ_ext over a record: the force observer run over it, the smoother after it, and the noise
levels estimated by maximum likelihood from its innovations (Schweppe 1965), with their CRLB.

Numerics only: ``step`` is the force observer's step Function called by port name (the
generated ``force_observer_step``, or its in-memory twin), as
``step(z=…, tau=…, x_hat=…, P=…, dt=…, r_var=…, sigma_w=…, sigma_a=…, sigma_f=…, rate=…,
theta=…)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from runtime.force.smoother import rts

#: The record of a filter run that a smoother takes.
KEPT = ("x_post", "P_post", "x_next", "P_next", "Phi")


@dataclass(frozen=True)
class NoiseLevels:
    """σ_q [rad] (encoders), σ_w [N·m·s^½] (torque noise, the same on every joint), σ_f
    [N·m·s^-½] (τ_ext's random walk, the same on every joint), σ_a [rad·s^-1.5]."""

    sigma_q: float
    sigma_w: float
    sigma_f: float
    sigma_a: float = 0.0


def run_filter(step, z, tau, *, dt: float, theta, levels: NoiseLevels, rate=None,
               keep: bool = False) -> dict:
    """The force observer over a record (rows: samples; z the encoder positions, τ the
    commanded torques). Returns, after each sample's update, ``tau_ext``, its covariance
    ``cov`` (N × n × n) and ``sigma``, the estimates ``q`` and ``qdot``; the innovations'
    negative log-likelihood ``nll``; and, with ``keep``, the arrays of :data:`KEPT`."""
    z, tau = np.asarray(z, float), np.asarray(tau, float)
    samples, n = z.shape
    rate = np.zeros(n) if rate is None else np.asarray(rate, float)
    x = np.r_[z[0], np.zeros(2 * n)]
    P = np.diag([levels.sigma_q ** 2] * n + [1.0] * (2 * n))   # q̇ and τ_ext unknown at first
    fixed = {"dt": dt, "r_var": levels.sigma_q ** 2, "sigma_w": levels.sigma_w * np.eye(n),
             "sigma_a": levels.sigma_a, "sigma_f": np.full(n, levels.sigma_f), "rate": rate,
             "theta": theta}
    kept = {key: np.empty((samples, 3 * n) if key.startswith("x") else (samples, 3 * n, 3 * n))
            for key in KEPT} if keep else None
    state, cov, nll = np.empty((samples, 3 * n)), np.empty((samples, n, n)), 0.0
    for k in range(samples):
        out = step(z=z[k], tau=tau[k], x_hat=x, P=P, **fixed)
        post, P_post = np.asarray(out["x_post"]).ravel(), np.asarray(out["P_post"])
        state[k], cov[k] = post, P_post[2 * n:, 2 * n:]
        if k:                                    # the first sample has no prediction
            nu, S = np.asarray(out["nu"]).ravel(), np.asarray(out["S"])
            c = np.linalg.cholesky(S)
            w = np.linalg.solve(c, nu)
            nll += np.log(np.diag(c)).sum() + 0.5 * w @ w + 0.5 * n * np.log(2 * np.pi)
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


#: Nelder–Mead's tolerance in log σ: 0.5 %, below the CRLB of the best-informed level (σ_q:
#: 1.2 % on 2000 samples of the double pendulum); the likelihood's tolerance is 0.01 (a
#: hundredth of the unit in which it differs between noise levels worth telling apart).
XATOL = 5e-3
#: The noise levels :func:`estimate_noise` can fit, by their NoiseLevels field.
FITTABLE = ("sigma_q", "sigma_w", "sigma_f")


def estimate_noise(step, z, tau, *, dt: float, theta, start: NoiseLevels,
                   fit=("sigma_w", "sigma_f"), rate=None) -> dict:
    """The maximum-likelihood noise levels of a record: the innovations' negative
    log-likelihood minimised over log σ of the ``fit`` levels (Nelder–Mead from ``start``),
    and their CRLB from its curvature there (a central-difference Hessian in log σ).

    Returns ``levels`` (a NoiseLevels), ``log_std`` (the CRLB std of each fitted log σ, i.e.
    its relative std), ``nll`` and ``evaluations``."""
    unknown = [name for name in fit if name not in FITTABLE]
    if unknown:
        raise ValueError(f"cannot fit {unknown}; fit some of {FITTABLE}")
    base = {name: getattr(start, name) for name in ("sigma_q", "sigma_w", "sigma_f",
                                                     "sigma_a")}

    def levels(logs):
        return NoiseLevels(**(base | dict(zip(fit, np.exp(logs)))))

    def nll(logs):
        return run_filter(step, z, tau, dt=dt, theta=theta, levels=levels(logs),
                          rate=rate)["nll"]

    x0 = np.log([base[name] for name in fit])
    best = scipy.optimize.minimize(nll, x0, method="Nelder-Mead",
                                   options={"xatol": XATOL, "fatol": 1e-2})
    h, m = 0.05, len(fit)
    H = np.empty((m, m))
    f0 = best.fun
    for i in range(m):
        for j in range(i, m):
            ei, ej = np.eye(m)[i] * h, np.eye(m)[j] * h
            if i == j:
                H[i, i] = (nll(best.x + ei) - 2 * f0 + nll(best.x - ei)) / h ** 2
            else:
                H[i, j] = H[j, i] = (nll(best.x + ei + ej) - nll(best.x + ei - ej)
                                     - nll(best.x - ei + ej) + nll(best.x - ei - ej)) / (4 * h * h)
    # A level the record does not inform (its likelihood flat, e.g. σ_w of a record without
    # process noise, driven towards 0) has no CRLB: None, as for an indefinite curvature.
    if np.all(np.linalg.eigvalsh(H) > 0):
        stds = [float(v) for v in np.sqrt(np.diag(np.linalg.inv(H)))]
    else:
        stds = [float(np.sqrt(1 / H[i, i])) if H[i, i] > 0 and abs(best.x[i] - x0[i]) < 20
                else None for i in range(m)]
    return {"levels": levels(best.x), "log_std": dict(zip(fit, stds)),
            "nll": float(best.fun), "evaluations": int(best.nfev)}
