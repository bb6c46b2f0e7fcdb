"""A record whose external torque is known, for the force observers' tests: the double pendulum
URDF (damping included) integrated by scipy's DOP853 at 1e-11 under a commanded torque and a
τ_ext that steps — an integration this repository's code does not do."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from itogen.symbolic.codegen.workspace import Workspace
from itogen.symbolic.dynamics.models import from_urdf
from tests.helpers import robot_urdf

DT = 1e-3


def tau_ext(t):
    """0 for 0.5 s, then a step, then a slow sine on joint 1 [N·m]."""
    on = t >= 0.5
    return np.array([0.3 * on + 0.1 * on * np.sin(2 * t), -0.2 * on])


def tau_cmd(t):
    return np.array([0.4 * np.sin(3 * t), 0.1 * np.cos(2 * t)])


def stepped_record(duration: float = 2.0):
    """(t, q, q̇, τ, τ_ext) of the double pendulum (damping included) over ``duration`` at 1 kHz, by
    scipy's DOP853 at 1e-11 — an integration this repository's code does not do."""
    ws = Workspace(from_urdf(robot_urdf("double_pendulum")))
    psi, theta, n = ws.function("psi"), ws.model.param_nominal, ws.n
    t = np.arange(0, duration + DT / 2, DT)

    def f(s, x):
        return np.array(psi(x, tau_cmd(s) + tau_ext(s), theta)).ravel()

    sol = solve_ivp(f, (0, t[-1]), np.array([0.3, -0.2, 0.0, 0.0]), method="DOP853",
                    t_eval=t, rtol=1e-11, atol=1e-12)
    x = sol.y.T
    return ws, t, x[:, :n], x[:, n:], np.array([tau_cmd(s) for s in t]), \
        np.array([tau_ext(s) for s in t])


def run_momentum_observer(ws, q, qdot, tau, K_O):
    """The momentum observer's r over a record (rows: samples), by the runtime's loop on the
    in-memory step."""
    from itogen.runtime.force.momentum import run_momentum_observer as run
    from itogen.symbolic.force.momentum_observer import momentum, momentum_observer_step

    return run(momentum_observer_step(ws), momentum(ws), q, qdot, tau, K_O=K_O, dt=DT,
               theta=ws.model.param_nominal)


def run_force_ekf(ws, z, tau, *, sigma_q, sigma_f, sigma_w=1e-4, keep=False):
    """τ̂_ext and its std at each sample (after that sample's update) over a record of encoder
    positions ``z``, τ_ext a random walk of intensity ``sigma_f``, by the runtime's
    :func:`~runtime.force.ekf.run_filter` on the in-memory step; ``keep``: also the
    record a smoother takes."""
    from itogen.runtime.force.ekf import NoiseLevels, run_filter
    from itogen.symbolic.force.force_ekf import force_observer_step

    run = run_filter(force_observer_step(ws), z, tau, dt=DT, theta=ws.model.param_nominal,
                     levels=NoiseLevels(sigma_q=sigma_q, sigma_w=sigma_w, sigma_f=sigma_f),
                     keep=keep)
    return (run["tau_ext"], run["sigma"], run["kept"]) if keep else (run["tau_ext"],
                                                                      run["sigma"])


def pushed_record(urdf: Path, link: str, force, *, duration: float, start: float = 0.4):
    """(ws, t, q, q̇, τ, τ_ext, J_v) of an arm whose ``link`` origin is pushed by the constant
    world ``force`` [N] from ``start`` on (τ_ext = J_vᵀ f), under small sinusoidal commanded
    torques, integrated by DOP853; J_v (N × 3 × n) along the true motion."""
    from itogen.symbolic.dynamics.models.link_kinematics import link_functions

    ws = Workspace(from_urdf(urdf))
    psi, theta, n = ws.function("psi"), ws.model.param_nominal, ws.n
    _, jac = link_functions(ws.model, link)
    t = np.arange(0, duration + DT / 2, DT)
    force = np.asarray(force, float)

    def cmd(s):
        return 0.05 * np.sin(3 * s + np.arange(n))

    def ext(s, q):
        return (np.array(jac(q))[:3].T @ force) * (s >= start)

    def f(s, x):
        return np.array(psi(x, cmd(s) + ext(s, x[:n]), theta)).ravel()

    sol = solve_ivp(f, (0, t[-1]), np.zeros(2 * n), method="DOP853", t_eval=t, rtol=1e-10,
                    atol=1e-12)
    x = sol.y.T
    Jv = np.array([np.array(jac(xk[:n]))[:3] for xk in x])
    return (ws, t, x[:, :n], x[:, n:], np.array([cmd(s) for s in t]),
            np.array([ext(s, xk[:n]) for s, xk in zip(t, x)]), Jv)


def controlled_pushed_record(urdf: Path, link: str, force, *, duration: float = 2.0,
                             contact=(0.8, 1.5), seed: int = 1, sigma_q: float = 1e-4):
    """A record as an arm under control gives it: computed-torque tracking of small sines
    around the middle of the limits, commanded at 1 kHz and held (ZOH), the plant integrated
    by DOP853 within each sample, ``link`` pushed by the world ``force`` [N] during
    ``contact``; encoders with N(0, σ_q²) noise. Returns (ws, t, z, τ, τ_ext)."""
    from itogen.symbolic.dynamics.models.link_kinematics import link_functions

    ws = Workspace(from_urdf(urdf))
    model = ws.model
    psi, N, M = ws.function("psi"), ws.function("N"), ws.function("M")
    theta, n = model.param_nominal, model.n
    _, jac = link_functions(model, link)
    finite = np.isfinite(model.q_lower + model.q_upper)
    q0 = np.where(finite, (model.q_lower + model.q_upper) / 2, 0.0) + 0.2
    t = np.arange(0, duration + DT / 2, DT)
    force = np.asarray(force, float)

    def command(s, x):
        q, v = x[:n], x[n:]
        target = q0 + 0.1 * np.sin(2 * s + np.arange(n))
        return (np.array(N(q, v, theta)).ravel()
                + np.array(M(q, theta)) @ (100 * (target - q) - 20 * v))

    def ext(s, q):
        return (np.array(jac(q))[:3].T @ force) * (contact[0] <= s < contact[1])

    x, states, commands = np.r_[q0, np.zeros(n)], [], []
    for k in range(t.size):
        states.append(x)
        u = command(t[k], x)
        commands.append(u)
        if k + 1 < t.size:
            x = solve_ivp(lambda s, y, u=u: np.array(psi(y, u + ext(s, y[:n]), theta)).ravel(),
                          (t[k], t[k + 1]), x, method="DOP853", rtol=1e-9,
                          atol=1e-11).y[:, -1]
    X = np.array(states)
    z = X[:, :n] + sigma_q * np.random.default_rng(seed).standard_normal((t.size, n))
    return ws, t, z, np.array(commands), np.array([ext(s, xk[:n]) for s, xk in zip(t, X)])


def assert_beats_the_tuned_observer(errors: dict, *, ekf_contact: float) -> None:
    """``itogen force --tune``'s errors against the goals: the smoother ≤ 0.7 of the tuned
    momentum observer's contact error and ≤ 0.5 of its free-motion false force, its 2σ band
    never overconfident (coverage ≥ 0.90), and the EKF's contact error ≤ ``ekf_contact`` of
    the observer's."""
    ratios = errors["against_mo_diff"]
    assert ratios["ekf"]["relative_rms_contact"] <= ekf_contact, ratios
    assert ratios["smoother"]["relative_rms_contact"] <= 0.7, ratios
    assert ratios["smoother"]["rms_false_force_free"] <= 0.5, ratios
    assert errors["smoother"]["coverage_2sigma"] >= 0.90, errors["smoother"]
