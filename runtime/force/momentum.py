"""The momentum observer over a record (the generated ``momentum_observer_step``, called by port
name), and the velocity the field feeds it: low-passed differences of the encoders."""

from __future__ import annotations

import numpy as np

from itogen.runtime.force.ekf import V_EPS, friction_inputs


def lowpass_difference(q, dt: float, cutoff: float):
    """Backward differences of q through a first-order low-pass of ``cutoff`` [Hz] (rows:
    samples; the first sample's velocity is 0)."""
    q = np.asarray(q, float)
    raw = np.vstack([np.zeros((1, q.shape[1])), np.diff(q, axis=0) / dt])
    a, v = 1 - np.exp(-2 * np.pi * cutoff * dt), np.zeros_like(q)
    for k in range(1, len(q)):
        v[k] = v[k - 1] + a * (raw[k] - v[k - 1])
    return v


def run_momentum_observer(step, p_of, q, qdot, tau, *, K_O, dt: float, theta, coulomb=None,
                          v_eps: float = V_EPS):
    """The residual r (rows: samples) of the momentum observer over a record; ``p_of`` is the
    generated ``momentum`` (p0 = M(q₀) q̇₀); ``K_O`` [1/s], a number or one per joint;
    ``coulomb``: the joints' dry friction f_c [N·m] (None: none), smoothed by ``v_eps``."""
    inputs = momentum_inputs(step, p_of, q, qdot, tau, theta=theta, coulomb=coulomb,
                             v_eps=v_eps)
    return momentum_residual(*inputs, np.asarray(K_O, float)[None], dt=dt)[0]


def momentum_inputs(step, p_of, q, qdot, tau, *, theta, coulomb=None, v_eps: float = V_EPS):
    """What the observer's recursion takes from the model at each sample, by the generated
    step: p_k − p₀ (its r at K_O = 1 with no integral) and u_k = τ_k − β_k − f_c tanh(q̇/v_ε)."""
    q, qdot, tau = (np.asarray(a, float) for a in (q, qdot, tau))
    n = q.shape[1]
    p0 = np.asarray(p_of(q=q[0], qdot=qdot[0], theta=theta)["p"]).ravel()
    zero, one = np.zeros(n), np.ones(n)
    friction = friction_inputs(coulomb, n, v_eps)
    moved, u = np.empty_like(tau), np.empty_like(tau)
    for k in range(len(tau)):
        out = step(q=q[k], qdot=qdot[k], tau=tau[k], p0=p0, K_O=one, dt=0.0, theta=theta,
                   integral=zero, u_prev=zero, r_prev=zero, **friction)
        moved[k], u[k] = np.asarray(out["r"]).ravel(), np.asarray(out["u"]).ravel()
    return moved, u


def momentum_residual(moved, u, K_O, *, dt: float):
    """r for each row of gains ``K_O`` (G × n, or G × 1) at once: the generated step's
    recursion, I_k = I_{k−1} + Δ(½(u_{k−1} + u_k) + r_{k−1}), r_k = K_O (p_k − p₀ − I_k), with
    I₀ = 0 (:func:`symbolic.force.momentum_observer.momentum_observer_step`). Returns G × N × n."""
    K = np.asarray(K_O, float)
    K = np.broadcast_to(K.reshape(K.shape[0], -1), (K.shape[0], u.shape[1]))
    r = np.empty((K.shape[0], *u.shape))
    integral = np.zeros(K.shape)
    r[:, 0] = K * moved[0]
    for k in range(1, len(u)):
        integral = integral + dt * (0.5 * (u[k - 1] + u[k]) + r[:, k - 1])
        r[:, k] = K * (moved[k] - integral)
    return r
