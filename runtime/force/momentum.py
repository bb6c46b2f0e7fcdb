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


#: The grid over which ``tune`` picks the momentum observers' K_O [1/s] and cutoff [Hz]: up to
#: K_O Δ = 0.5 and a cutoff of a fifth of the sampling rate at 1 kHz.
TUNE_K_O = (5.0, 10.0, 25.0, 50.0, 100.0, 200.0, 500.0)
TUNE_CUTOFF = (5.0, 10.0, 20.0, 50.0, 100.0, 200.0)


def tune_momentum_observers(mo_step, p_of, rec, run, settled, *, theta, coulomb=None,
                            v_eps: float = V_EPS) -> dict:
    """The momentum observers at their best on this record's truth: K_O (and, on differenced
    encoders, the cutoff) over :data:`TUNE_K_O` × :data:`TUNE_CUTOFF`, scored by the RMS error
    in contact, from the settled samples. What the field would reach by hand-tuning, given
    the truth — the yardstick the stochastic estimates are measured against."""
    truth = rec.tau_ext[settled]
    contact = np.linalg.norm(truth, axis=1) > 1e-9
    gains = np.array(TUNE_K_O)[:, None]

    def score(r):
        err = r[settled] - truth
        return float(np.sqrt(np.mean(err[contact] ** 2))) if contact.any() else float(
            np.sqrt(np.mean(err ** 2)))

    best = {}
    for cutoff in (None, *TUNE_CUTOFF):
        q, v = ((run["q"], run["qdot"]) if cutoff is None
                else (rec.q, lowpass_difference(rec.q, rec.dt, cutoff)))
        name = "mo_ekf" if cutoff is None else "mo_diff"
        inputs = momentum_inputs(mo_step, p_of, q, v, rec.tau, theta=theta, coulomb=coulomb,
                                 v_eps=v_eps)
        for K_O, r in zip(TUNE_K_O, momentum_residual(*inputs, gains, dt=rec.dt)):
            if name not in best or score(r) < best[name]["score"]:
                best[name] = {"score": score(r), "K_O": K_O, "cutoff_hz": cutoff, "r": r}
    return best
