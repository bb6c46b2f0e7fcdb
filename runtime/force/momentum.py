"""The momentum observer over a record (the generated ``momentum_observer_step``, called by port
name), and the velocity the field feeds it: low-passed differences of the encoders."""

from __future__ import annotations

import numpy as np


def lowpass_difference(q, dt: float, cutoff: float):
    """Backward differences of q through a first-order low-pass of ``cutoff`` [Hz] (rows:
    samples; the first sample's velocity is 0)."""
    q = np.asarray(q, float)
    raw = np.vstack([np.zeros((1, q.shape[1])), np.diff(q, axis=0) / dt])
    a, v = 1 - np.exp(-2 * np.pi * cutoff * dt), np.zeros_like(q)
    for k in range(1, len(q)):
        v[k] = v[k - 1] + a * (raw[k] - v[k - 1])
    return v


def run_momentum_observer(step, p_of, q, qdot, tau, *, K_O, dt: float, theta):
    """The residual r (rows: samples) of the momentum observer over a record; ``p_of`` is the
    generated ``momentum`` (p0 = M(q₀) q̇₀); ``K_O`` [1/s], a number or one per joint."""
    q, qdot, tau = (np.asarray(a, float) for a in (q, qdot, tau))
    n = q.shape[1]
    gains = np.broadcast_to(np.asarray(K_O, float), (n,)).copy()
    p0 = np.asarray(p_of(q=q[0], qdot=qdot[0], theta=theta)["p"]).ravel()
    state = {"integral": np.zeros(n), "u_prev": np.zeros(n), "r_prev": np.zeros(n)}
    r = np.empty_like(tau)
    for k in range(len(tau)):
        out = step(q=q[k], qdot=qdot[k], tau=tau[k], p0=p0, K_O=gains,
                   dt=0.0 if k == 0 else dt, theta=theta, **state)
        r[k] = np.asarray(out["r"]).ravel()
        state = {"integral": np.asarray(out["integral_next"]).ravel(),
                 "u_prev": np.asarray(out["u"]).ravel(), "r_prev": r[k]}
    return r
