"""Steps that stay stable for any damping a URDF gives: the EKF's Rosenbrock prediction, the
plant's drift-implicit substep and the computed torque of a sampled loop.

The reference is a joint whose motion is known exactly: one revolute joint about the vertical
axis (no gravity torque), inertia I and damping d, so q̈ = (τ − d q̇)/I with λ = d/I from 10² to
10⁶ s⁻¹ (a URDF's damped light wrist is 1.5·10⁴, and 10⁶ is the bound the loop is built for).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from itogen.symbolic.codegen.workspace import Workspace
from itogen.symbolic.control import closed_loop, laws
from itogen.symbolic.dynamics.models import from_urdf
from itogen.symbolic.stochastic.observers import cd_ekf

DT = 1e-3
INERTIA = 1e-4           # [kg·m²]

URDF = """<?xml version="1.0"?>
<robot name="damped_{tag}">
  <link name="base"/>
  <link name="rotor"><inertial><mass value="0.1"/>
    <inertia ixx="{I}" ixy="0" ixz="0" iyy="{I}" iyz="0" izz="{I}"/></inertial></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="rotor"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="5"/>
    <dynamics damping="{d}"/></joint>
</robot>
"""


@pytest.fixture(scope="module", params=[1e2, 1e4, 1e6], ids=lambda r: f"lambda={r:g}")
def damped(request, tmp_path_factory):
    """A one-joint model with M⁻¹D = λ, and λ."""
    rate = request.param
    path = tmp_path_factory.mktemp("stiff") / "damped.urdf"
    path.write_text(URDF.format(tag=int(rate), I=INERTIA, d=rate * INERTIA))
    return Workspace(from_urdf(path)), rate


def ros2_stability(z):
    """R(z) of ROS2: (1 + (1 − 2γ)z)/(1 − γz)²."""
    g = cd_ekf.ROS2_GAMMA
    return (1 + (1 - 2 * g) * z) / (1 - g * z) ** 2


def test_ekf_prediction_is_l_stable_where_rk4_explodes(damped):
    """From q̇0 under a torque that holds q̇∞ = τ/d: the prediction's velocity deviation from
    q̇∞ is R(−λΔ) of the initial one exactly (the ODE is linear), |R| ≤ 1 for every λ and
    R → 0 as λΔ → ∞; RK4's factor is its polynomial, 1.7e2 at λΔ = 10 already."""
    ws, rate = damped
    theta = ws.model.param_nominal
    v0, v_inf = 1.0, 0.2
    tau = np.array([rate * INERTIA * v_inf])
    x0 = np.array([0.1, v0])
    z = -rate * DT
    for scheme, factor in (("rosenbrock", ros2_stability(z)),
                           ("rk4", 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)):
        fn = cd_ekf.ekf_propagate(ws, scheme=scheme)
        x1, P1 = (np.array(v) for v in fn(x0, np.zeros((2, 2)), tau, DT, np.zeros((1, 1)),
                                          0.0, theta))
        assert x1[1, 0] - v_inf == pytest.approx(factor * (v0 - v_inf), rel=1e-9, abs=1e-12)
        if scheme == "rosenbrock":
            assert abs(factor) <= 1 and abs(factor) <= 4 / (cd_ekf.ROS2_GAMMA * abs(z))
            assert np.all(np.isfinite(P1))


def test_plant_substep_is_stable_and_exact_at_rest_force_balance(damped):
    """The drift-implicit substep: q̇ → q̇∞ = τ/d monotonically for any λh (explicit
    Euler–Maruyama oscillates and grows once λh > 2), and q̇∞ is its fixed point exactly."""
    ws, rate = damped
    theta = ws.model.param_nominal
    substep = closed_loop.plant_substep(ws)
    h, v_inf = DT / closed_loop.N_SUB, 0.2
    tau = np.array([rate * INERTIA * v_inf])
    x = np.array([0.0, 1.0])
    for _ in range(50):
        x_next = np.ravel(np.array(substep(x, tau, np.zeros(1), h, np.zeros((1, 1)), 0.0, theta)))
        assert abs(x_next[1] - v_inf) <= abs(x[1] - v_inf) + 1e-15
        x = x_next
    fixed = np.ravel(np.array(substep(np.array([0.0, v_inf]), tau, np.zeros(1), h,
                                      np.zeros((1, 1)), 0.0, theta)))
    assert fixed[1] == pytest.approx(v_inf, rel=1e-14)
    decay = (1.0 - v_inf) / (1 + rate * h) ** 50           # backward Euler, 50 substeps
    assert x[1] - v_inf == pytest.approx(decay, rel=1e-9, abs=1e-15)


def test_computed_torque_inverts_the_sampled_step(damped):
    """τ = (M + ΔD) a + N: held over Δ through the drift-implicit model it gives the commanded
    velocity change a·Δ exactly, whatever λΔ ((3.32)'s M gives a·Δ/(1 + λΔ))."""
    ws, rate = damped
    theta = ws.model.param_nominal
    x_hat = np.array([0.0, 0.3])
    a = 2.0                                              # commanded acceleration [rad/s²]
    torque = laws.ctc_torque(ws)(x_hat, np.zeros(2), np.array([a]), np.zeros((1, 1)),
                                 np.zeros((1, 1)), DT, theta)
    psi_h = ws.function("psi_implicit")(x_hat, torque, DT, theta)
    assert float(np.array(psi_h)[1, 0]) == pytest.approx(a, rel=1e-12)


def test_phantom_prediction_error_per_step_against_a_fine_reference():
    """At random Phantom states (non-stiff, ‖psi_jac‖Δ ≈ 0.1) the Rosenbrock mean is within
    5e-5 of a 400-substep RK4 reference, relative to the state: a second-order method's local
    error is about (‖J‖Δ)³/6 ≈ 2e-4 at most (measured 1.0e-5 with |q̇| ≤ 2 rad/s; RK4's own
    step: 7e-14). In velocity that is 2e-5 rad/s a step, 1/800 of Test A's process noise over
    one step (σ_w/m11·√Δ ≈ 0.016 rad/s)."""
    from itogen.symbolic.dynamics.models import load_model

    ws = Workspace(load_model("phantom_omni"))
    theta = ws.model.param_nominal
    psi = ws.function("psi")
    fn = cd_ekf.ekf_propagate(ws)
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(10):
        x = np.r_[rng.uniform(-0.5, 0.5, 2), rng.uniform(-2, 2, 2)]
        tau = rng.uniform(-0.2, 0.2, 2)
        x_ref, h = x.copy(), DT / 400
        for _ in range(400):
            k1 = np.array(psi(x_ref, tau, theta)).ravel()
            k2 = np.array(psi(x_ref + h / 2 * k1, tau, theta)).ravel()
            k3 = np.array(psi(x_ref + h / 2 * k2, tau, theta)).ravel()
            k4 = np.array(psi(x_ref + h * k3, tau, theta)).ravel()
            x_ref = x_ref + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x1 = np.array(fn(x, np.zeros((4, 4)), tau, DT, np.zeros((2, 2)), 0.0, theta)[0]).ravel()
        worst = max(worst, np.max(np.abs(x1 - x_ref)) / np.max(np.abs(x_ref)))
    assert worst <= 5e-5, worst
    assert math.isfinite(worst)
