"""Kernels called, not inlined: structure, flat counts, the series Φ, the bundle, workspaces.

The structured Functions must compute what their flat forms compute; the manifest's
``n_instructions`` must be the flat form's; the EKF's series Φ must stay close to the exact
Jacobian of the RK4 step; the serialized bundle must store a shared kernel once.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import itogen
from itogen.runtime.core import loader
from itogen.symbolic import kernels
from itogen.symbolic.codegen.workspace import Workspace
from itogen.symbolic.codegen.writer import pack_stream
from itogen.symbolic.control import control_step
from itogen.symbolic.dynamics.models import load_model, planar_arm
from itogen.symbolic.estimation import master_slave
from itogen.symbolic.stochastic.observers import cd_ekf
from itogen.symbolic.stochastic.observers.common import rk4


@pytest.fixture(scope="module")
def phantom():
    return Workspace(load_model("phantom_omni"))


@pytest.fixture(scope="module")
def arm6():
    return Workspace(planar_arm(6, lengths=[0.3] * 6, masses=[1.0] * 6))


def _step_inputs(fn, model, rng):
    """Plausible control-step inputs: a P near test-a's P(0), nominal θ, Test A's ctrl."""
    from itogen.runtime.core.scenario import load_scenario

    n = model.n
    args = {fn.name_in(i): rng.uniform(-0.3, 0.3, fn.sparsity_in(i).shape)
            for i in range(fn.n_in())}
    args["P"] = np.diag([1e-6] * n + [1e-4] * n)
    args["theta"] = model.model.param_nominal
    layout = control_step.control_layout(model)
    sc = load_scenario("test-a")
    if n != 2:
        sc.data["workbook"].update(kp=[1.0] * n, kd=[0.1] * n)
    args["ctrl"] = sc.ctrl_vector(layout, n)
    return [args[fn.name_in(i)] for i in range(fn.n_in())]


def test_large_kernels_are_calls_small_ones_inlined(arm6, phantom):
    """With n = 6, psi and psi_jac exceed INLINE_MAX and are call nodes of the control step;
    the step's own code is a few percent of its flat form. The Phantom's kernels are all
    below INLINE_MAX, so its control step is flat."""
    step = control_step.control_step_function(arm6, "fixed")
    called = {f.name() for f in step.find_functions()}
    assert {"psi", "psi_jac", "ekf_propagate"} <= called
    assert arm6.function("psi").n_instructions() > kernels.INLINE_MAX
    flat = control_step.control_step_function(arm6.flat_view(), "fixed")
    assert not flat.find_functions()
    assert step.n_instructions() < 0.1 * flat.n_instructions()
    small = control_step.control_step_function(phantom, "lyapunov")
    assert not small.find_functions()
    assert phantom.function("psi_jac").n_instructions() <= kernels.INLINE_MAX


@pytest.mark.parametrize("law", ["thesis", "lyapunov", "fixed", "workbook"])
def test_structured_step_equals_its_flat_form(arm6, law):
    rng = np.random.default_rng(1)
    step = control_step.control_step_function(arm6, law)
    flat = control_step.control_step_function(arm6.flat_view(), law)
    for _ in range(3):
        args = _step_inputs(step, arm6, rng)
        for a, b in zip(step.call(args), flat.call(args)):
            a, b = np.array(a), np.array(b)
            assert np.all(np.isfinite(b))
            assert np.max(np.abs(a - b)) <= 1e-12 * max(np.max(np.abs(b)), 1.0)


def test_manifest_counts_are_the_flat_rebuild(phantom):
    """n_instructions in the committed manifest = the flat SX form rebuilt now."""
    gen = itogen.load("phantom_omni")
    fns = gen.manifest["functions"]
    for law in ("lyapunov", "thesis"):
        flat = control_step.control_step_function(phantom.flat_view(), law)
        assert fns[f"control_step_{law}"]["n_instructions"] == flat.n_instructions()
    assert fns["control_step_lyapunov"]["n_instructions"] <= 1200     # the target of the kernels


def test_series_phi_is_close_to_the_exact_rk4_jacobian(phantom):
    """P after one step with the series Φ (A at RK4's midpoint) against the exact Φ, at
    random states with ‖AΔ‖ up to 0.1: measured 2.2e-7 relative; with A at x̂⁺ it would be
    6.6e-5 — the bound tells the two apart."""
    series = cd_ekf.ekf_propagate(phantom, scheme="rk4")
    exact = cd_ekf.ekf_propagate(phantom, scheme="rk4-exact")
    theta = phantom.model.param_nominal
    rng = np.random.default_rng(0)
    P = np.diag([1e-6, 1e-6, 1e-4, 1e-4])
    worst = 0.0
    for _ in range(100):
        x = np.r_[rng.uniform(-0.5, 0.5, 2), rng.uniform(-2, 2, 2)]
        tau = rng.uniform(-0.4, 0.4, 2)
        xs, Ps = (np.array(v) for v in series(x, P, tau, 1e-3, 1e-3, 0.0, theta))
        xe, Pe = (np.array(v) for v in exact(x, P, tau, 1e-3, 1e-3, 0.0, theta))
        assert np.max(np.abs(xs - xe)) <= 1e-15 * np.max(np.abs(xe))   # the same RK4 state
        worst = max(worst, np.max(np.abs(Ps - Pe)) / np.max(np.abs(Pe)))
    assert worst <= 1e-5


def test_exact_phi_by_stages_equals_ad_through_rk4(phantom):
    """The chain rule through the four stages is the Jacobian AD gives."""
    step = cd_ekf.rk4_step_exact(phantom)
    x, tau = ca.SX.sym("x", 4), ca.SX.sym("tau", 2)
    psi = phantom.flat_view().function("psi")
    theta = phantom.model.param_nominal
    x_next = rk4(lambda y: psi(y, tau, theta), x, 1e-3)
    ad = ca.Function("ad", [x, tau], [ca.jacobian(x_next, x)])
    rng = np.random.default_rng(2)
    for _ in range(20):
        xv, tv = rng.uniform(-1, 1, 4), rng.uniform(-0.4, 0.4, 2)
        a = np.array(step(xv, tv, 1e-3, theta)[1])
        b = np.array(ad(xv, tv))
        assert np.max(np.abs(a - b)) <= 1e-13


def test_bundle_stores_a_shared_kernel_once():
    x = ca.SX.sym("x", 20)
    e = x
    for _ in range(20):
        e = ca.sin(e) * ca.cos(e[::-1]) + e
    kernel = ca.Function("kernel", [x], [e], {"never_inline": True})
    y = ca.SX.sym("y", 20)
    a = ca.Function("a", [y], [kernel(y) + kernel(2 * y)])
    b = ca.Function("b", [y], [kernel(3 * y)])
    stream = ca.StringSerializer()
    stream.pack([kernel, a, b])
    text = stream.encode()
    assert len(text) < 0.5 * sum(len(f.serialize()) for f in (kernel, a, b))
    fns = ca.StringDeserializer(loader.unpack_stream(pack_stream(text))).unpack()
    v = np.linspace(0, 1, 20)
    assert np.array_equal(np.array(fns[1](v)), np.array(a(v)))


def test_blocked_accumulation_equals_one_sum(phantom):
    ne = master_slave.normal_equations_function(phantom)
    blocked = master_slave.accumulate(ne, chunk=400, block=20)
    plain = ne.map("plain", "serial", 400, [7, 8], [0, 1, 2])
    rng = np.random.default_rng(3)
    args = [rng.uniform(-0.1, 0.1, blocked.sparsity_in(i).shape) for i in range(9)]
    args[7] = 1e-3
    for a, b in zip(blocked.call(args), plain.call(args)):
        a, b = np.array(a), np.array(b)
        assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b))
