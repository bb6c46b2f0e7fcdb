"""The discrete momentum observer (symbolic/momentum.py) on a record whose external torque is
known: a URDF arm integrated finely under a commanded torque and a τ_ext that steps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from symbolic.models import from_urdf
from symbolic.momentum import momentum, momentum_observer_step
from symbolic.workspace import Workspace

URDFS = Path(__file__).resolve().parents[1] / "fixtures" / "urdf"
DT = 1e-3


def tau_ext(t):
    """0 for 0.5 s, then a step, then a slow sine on joint 1 [N·m]."""
    on = t >= 0.5
    return np.array([0.3 * on + 0.1 * on * np.sin(2 * t), -0.2 * on])


def tau_cmd(t):
    return np.array([0.4 * np.sin(3 * t), 0.1 * np.cos(2 * t)])


@pytest.fixture(scope="module")
def record():
    """(t, q, q̇, τ, τ_ext) of the double pendulum (damping included) over 2 s at 1 kHz, by
    scipy's DOP853 at 1e-11 — an integration this repository's code does not do."""
    ws = Workspace(from_urdf(URDFS / "double_pendulum.urdf"))
    psi, theta, n = ws.function("psi"), ws.model.param_nominal, ws.n
    t = np.arange(0, 2.0 + DT / 2, DT)

    def f(s, x):
        return np.array(psi(x, tau_cmd(s) + tau_ext(s), theta)).ravel()

    sol = solve_ivp(f, (0, t[-1]), np.array([0.3, -0.2, 0.0, 0.0]), method="DOP853",
                    t_eval=t, rtol=1e-11, atol=1e-12)
    x = sol.y.T
    return ws, t, x[:, :n], x[:, n:], np.array([tau_cmd(s) for s in t]), \
        np.array([tau_ext(s) for s in t])


@pytest.mark.parametrize("K_O", [25.0, 100.0])
def test_residual_follows_the_external_torque(record, K_O):
    """r is τ_ext through the filter 1/(1 + s/K_O): after 5/K_O it matches the step to what
    forward Euler leaves (O(Δ)), and before the step it reads 0 (no false force)."""
    ws, t, q, qd, tau, ext = record
    theta, n = ws.model.param_nominal, ws.n
    step = momentum_observer_step(ws)
    p0 = np.array(momentum(ws)(q[0], qd[0], theta)).ravel()
    state = {"integral": np.zeros(n), "u_prev": np.zeros(n), "r_prev": np.zeros(n)}
    r = np.empty_like(ext)
    for k in range(t.size):
        out = step(q=q[k], qdot=qd[k], tau=tau[k], p0=p0, K_O=np.full(n, K_O),
                   dt=0.0 if k == 0 else DT, theta=theta, **state)
        r[k] = np.array(out["r"]).ravel()
        state = {"integral": np.array(out["integral_next"]).ravel(),
                 "u_prev": np.array(out["u"]).ravel(), "r_prev": r[k]}
    free = t < 0.5
    # No false force: O(Δ²) of the trapezoid, 1.9e-5 N·m here (forward Euler: 4e-3).
    assert np.abs(r[free]).max() < 1e-4, np.abs(r[free]).max()
    # The discrete filter r_k = (1 − K_O Δ) r_{k−1} + K_O Δ τ̄_ext of the same τ_ext (trapezoid
    # mean over the sample): what the observer is, without its integration error.
    expected = np.zeros_like(ext)
    for k in range(1, t.size):
        expected[k] = ((1 - K_O * DT) * expected[k - 1]
                       + K_O * DT * 0.5 * (ext[k - 1] + ext[k]))
    # Away from the step (whose sample the trapezoid mean straddles): after 5/K_O.
    settled = t > 0.5 + 5 / K_O
    err = np.abs(r[settled] - expected[settled]).max()
    # The trapezoid's O(Δ²) error, measured 3.4e-5 (K_O = 25) and 9.8e-5 N·m (K_O = 100);
    # with forward Euler's integral the same record is 4e-3 off in free motion alone.
    assert err < 5e-4 * np.abs(ext).max(), err
