"""The chained linearisation of one closed-loop sample (a URDF arm's Chapter 5 functions):
each block's Jacobian kernel against CasADi's Jacobian of the block, and the assembled Φ and Γ
against the Phantom's exact ones."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from itogen.symbolic.codegen.workspace import GenerateOptions, Workspace
from itogen.symbolic.control import closed_loop, control_step
from itogen.symbolic.dynamics.models import from_urdf
from itogen.symbolic.dynamics.models.catalogue import load_model
from itogen.symbolic.sensitivity import error_dynamics, linearisation
from itogen.symbolic.stochastic import sde
from itogen.symbolic.stochastic.observers import cd_ekf
from tests.helpers import robot_urdf


@pytest.fixture(scope="module")
def pendulum():
    """A damped two-joint URDF (friction_jac ≠ 0), so that the damping terms are exercised."""
    return Workspace(from_urdf(robot_urdf("double_pendulum")),
                     GenerateOptions(sensitivity=True, linearisation="chained"))


def _point(ws, rng):
    n = ws.n
    x = np.concatenate([rng.uniform(-1, 1, n), rng.uniform(-2, 2, n)])
    theta = np.asarray(ws.model.param_nominal, float)
    return x, theta


def test_plant_substep_lin_is_the_jacobian_of_the_substep(pendulum):
    ws, rng = pendulum, np.random.default_rng(1)
    n, h = ws.n, 1e-4
    sigma_w, sigma_a = np.diag(rng.uniform(0.01, 0.1, n)), 0.3
    sub = closed_loop.plant_substep(ws)
    x, tau, w = ca.SX.sym("x", 2 * n), ca.SX.sym("tau", n), ca.SX.sym("w", n)
    xs = ca.SX.sym("theta", ws.n_theta)
    nxt = sub(x, tau, w, h, sigma_w, sigma_a, xs)
    # ∂a/∂x, ∂a/∂τ, ∂a/∂w of the substep's acceleration a = (q̇⁺ − q̇)/h
    a = (nxt[n:] - x[n:]) / h
    ref = ca.Function("ref", [x, tau, w, xs], [nxt] + [ca.jacobian(a, v) for v in (x, tau, w)])
    lin = closed_loop.plant_substep_lin(ws)
    for _ in range(5):
        x0, theta = _point(ws, rng)
        tau0 = rng.uniform(-2, 2, n)
        expected = ref(x0, tau0, np.zeros(n), theta)
        got = lin(x0, tau0, h, sigma_w, sigma_a, theta)
        for e, g in zip(expected, got, strict=True):
            e, g = np.array(e), np.array(g)
            assert np.max(np.abs(e - g)) <= 1e-10 * max(np.max(np.abs(e)), 1.0)


@pytest.mark.parametrize("law", ["fixed", "lyapunov"])
def test_torque_lin_is_the_jacobian_of_the_saturated_torque(pendulum, law):
    ws, rng = pendulum, np.random.default_rng(2)
    n = ws.n
    spec, _ = ws.registry.resolve(law, None)
    flat = ws.flat_view()
    x_post, x_d, qdd = ca.SX.sym("x_post", 2 * n), ca.SX.sym("x_d", 2 * n), ca.SX.sym("a", n)
    ctrl, theta = ca.SX.sym("ctrl", control_step.ctrl_size(ws)), ca.SX.sym("theta", ws.n_theta)
    K_prev = ca.SX.sym("K_prev", n, 2 * n)
    p = control_step.unpack_ctrl(ws, ctrl)
    from itogen.symbolic.control.loop_specs import StepSymbols

    step = StepSymbols(z=ca.SX.zeros(n), x_hat=x_post, P=ca.SX.zeros(2 * n, 2 * n),
                       aux=ca.SX.zeros(2 * n), x_d=x_d, qddot_d=qdd, tau_prev=ca.SX.zeros(n),
                       K_prev=K_prev, theta=theta, p=p)
    K, _ = spec.gain(flat, step, x_post)
    tau, _ = control_step.saturate(spec.torque(flat, step, x_post, K), p["tau_max"])
    ref = ca.Function("ref", [x_post, x_d, qdd, K_prev, ctrl, theta],
                      [ca.jacobian(tau, x_post), tau])
    lin = linearisation.torque_lin(ws, law=law)
    layout = control_step.control_layout(ws)
    values = {"dt": 1e-3, "omega0": 20.0, "zeta0": 0.9, "E": 50.0, "eps_gain": 1e-18,
              "r_var": 1e-7, "sigma_a": 0.1}
    saturated = 0
    for trial in range(6):
        x0, th = _point(ws, rng)
        xd0 = x0 + rng.normal(0, 0.05, 2 * n)
        tau_max = np.full(n, 1e3) if trial < 3 else np.full(n, 0.05)   # some joints saturate
        parts = []
        for name, size in layout:
            if name == "tau_max":
                parts.append(tau_max)
            elif name == "Q_t":
                parts.append(np.eye(2 * n).ravel())
            else:
                parts.append(np.full(size, values.get(name, 0.0)))
        c = np.concatenate(parts)
        a0, kp = rng.normal(0, 1, n), rng.normal(0, 1, (n, 2 * n))
        J, t = ref(x0, xd0, a0, kp, c, th)
        got = lin(x0, xd0, a0, np.zeros(n), kp, c, th)
        saturated += int(np.sum(np.abs(np.array(t)) >= tau_max - 1e-12))
        assert np.max(np.abs(np.array(J) - np.array(got))) <= 1e-9 * max(
            np.max(np.abs(np.array(J))), 1.0)
    assert saturated > 0      # the mask was exercised


def test_rosenbrock_sensitivity_is_the_jacobian_of_the_step_of_the_linearised_drift():
    """With psi replaced by its linearisation at (x, τ), the ROS2 step's Jacobians are what
    ``rosenbrock_sensitivity`` writes out."""
    ws = Workspace(load_model("planar_arm_2"))
    n, dt, g = ws.n, 1e-3, cd_ekf.ROS2_GAMMA * 1e-3
    rng = np.random.default_rng(3)
    x0, theta = _point(ws, rng)
    tau0 = rng.normal(0, 1, n)
    J = np.array(ws.function("psi_jac")(x0, tau0, theta))
    B = np.vstack([np.zeros((n, n)), np.linalg.inv(np.array(ws.function("M")(x0[:n], theta)))])
    f0 = np.array(ws.function("psi")(x0, tau0, theta)).ravel()
    y, u = ca.SX.sym("y", 2 * n), ca.SX.sym("u", n)

    def psi_lin(z):
        return ca.DM(f0) + ca.DM(J) @ (z - ca.DM(x0)) + ca.DM(B) @ (u - ca.DM(tau0))

    W = ca.DM(np.eye(2 * n) - g * J)
    k1 = ca.solve(W, psi_lin(y))
    k2 = ca.solve(W, psi_lin(y + dt * k1) - 2 * k1)
    step = y + 1.5 * dt * k1 + 0.5 * dt * k2
    ref = ca.Function("ref", [y, u], [ca.jacobian(step, y), ca.jacobian(step, u)])
    Phi_ref, Gam_ref = (np.array(v) for v in ref(x0, tau0))
    xs, ts, th = ca.SX.sym("x", 2 * n), ca.SX.sym("t", n), ca.SX.sym("th", ws.n_theta)
    got = ca.Function("got", [xs, ts, th], list(cd_ekf.rosenbrock_sensitivity(ws, xs, ts, dt, th)))
    Phi, Gam = (np.array(v) for v in got(x0, tau0, theta))
    assert np.max(np.abs(Phi - Phi_ref)) <= 1e-12
    assert np.max(np.abs(Gam - Gam_ref)) <= 1e-14


def test_inverse_dynamics_jacobian_is_the_jacobian_of_M_a_plus_N(pendulum):
    ws, rng = pendulum, np.random.default_rng(4)
    n = ws.n
    x, a, th = ca.SX.sym("x", 2 * n), ca.SX.sym("a", n), ca.SX.sym("th", ws.n_theta)
    flat = ws.flat_view()
    ID = flat.function("M")(x[:n], th) @ a + flat.function("N")(x[:n], x[n:], th)
    f = ca.Function("f", [x, a, th], [ca.jacobian(ID, x), sde.inverse_dynamics_jacobian(
        ws, x, a, th)[0]])
    for _ in range(4):
        x0, theta = _point(ws, rng)
        ref, got = (np.array(v) for v in f(x0, rng.normal(0, 2, n), theta))
        assert np.max(np.abs(ref - got)) <= 1e-10 * max(np.max(np.abs(ref)), 1.0)


@pytest.mark.parametrize("law", ["fixed", "lyapunov"])
def test_chained_phi_and_gamma_against_the_exact_ones_on_the_phantom(law):
    """The plant's rows of Φ and Γ equal CasADi's Jacobian of the whole sample; the observer's
    differ by the ∂psi_jac/∂x̂⁺ terms the chained form leaves out (measured: 1.3e-4 relative
    at the first sample, 3e-6 after 0.15 s, for the fixed law)."""
    import itogen
    from itogen.runtime.core.scenario import load_scenario
    from itogen.runtime.sensitivity.analysis import horizon_inputs

    ws = Workspace(load_model("phantom_omni"), GenerateOptions(sensitivity=True))
    exact = error_dynamics.exact_mse_step_function(ws, law)
    chained = linearisation.chained_mse_step_function(ws, law)
    gen, sc = itogen.load("phantom_omni"), load_scenario("test-a")
    state, x_d, qdd, _, _ = horizon_inputs(gen, sc, law)
    ctrl = sc.ctrl_vector(gen.manifest["layouts"]["ctrl"], gen.n)
    theta_plant = gen.theta_nominal * 1.05
    n2 = 2 * gen.n
    worst = {"plant": 0.0, "observer": 0.0}
    for k in range(0, 200):
        args = {"state": state, "x_d": x_d[:, k], "qddot_d": qdd[:, k], "ctrl": ctrl,
                "theta_plant": theta_plant, "theta": gen.theta_nominal}
        a = exact(**args)
        if k % 40 == 0:
            b = chained(**args)
            for key in ("Phi", "Gamma"):
                e, c = np.array(a[key]), np.array(b[key])
                worst["plant"] = max(worst["plant"], float(
                    np.max(np.abs(e[:n2] - c[:n2])) / np.max(np.abs(e[:n2]))))
                worst["observer"] = max(worst["observer"], float(
                    np.max(np.abs(e[n2:] - c[n2:])) / np.max(np.abs(e[n2:]))))
            assert float(b["mse_mean"]) == pytest.approx(float(a["mse_mean"]), rel=1e-12,
                                                         abs=1e-300)
        state = np.array(a["state_next"]).ravel()
    assert worst["plant"] <= 1e-13
    assert 0 < worst["observer"] <= 1e-3
