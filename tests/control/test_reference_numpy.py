"""The hand-written numpy Phantom Omni loop (runtime/control/reference_numpy.py) against the
generated C.

Tolerances, and what was seen. M, N, psi, psi_jac: 1e-12 of each output's largest entry, seen
≤ 4e-15 (2000 states; N3 sums terms of different sizes). One control step: 1e-10, seen ≤ 5e-16
on x_post, x_next, P_next and ≤ 8e-14 on τ, Kp, Kd over the first 1000 samples of a run —
K̃ ∝ (Π S f)(Q_t⁻¹ f)ᵀ / |f|² turns a one-ulp difference of x̂ (|x̂| ~ 1) into
ulp·|x̂|/|f| with |f| ~ 1e-3; the numpy gain evaluated at the generated x̂ agrees to 7e-17.
Python loop vs ``closed_loop_sim`` over 300 samples: 1e-9, seen ≤ 2e-14 on x, x̂, ≤ 2e-13 on τ
and ≤ 3e-12 on Kp, Kd: the numpy and C plant steps round differently, and the loop carries each
sample's rounding into the next (over 10 s: 5e-14 on x, 1.3e-11 on Kp).
"""

from __future__ import annotations

import numpy as np
import pytest

import itogen
from itogen.runtime.control import reference_numpy as ref
from itogen.runtime.control.simulate import initial_state, run_seed
from itogen.runtime.core.scenario import load_scenario
from itogen.runtime.model.checks import thesis_N
from tests.helpers import assert_close

OUTPUTS = ("x_post", "x_next", "P_next", "aux_next", "tau", "Kp", "Kd", "status")
#: Samples of a test-a run at which the control step is compared (0: f = 0, the gain guard).
SAMPLES = (0, 1, 2, 10, 100, 299)


@pytest.fixture(scope="module")
def gen():
    return itogen.load("phantom_omni")


@pytest.fixture(scope="module")
def scenario():
    sc = load_scenario("test-a")
    sc.data["duration"] = 300 * sc.data["dt"]
    return sc


def test_ctrl_layout_matches_manifest(gen):
    assert [tuple(e) for e in gen.manifest["layouts"]["ctrl"]] == list(ref.CTRL_LAYOUT)
    bits = gen.manifest["layouts"]["status_bits"]
    assert (bits["measurement_skipped"], bits["gain_guard"], bits["saturated"],
            bits["nonfinite"]) == (ref.SKIPPED, ref.GUARDED, ref.SATURATED, ref.NONFINITE)


def test_model_functions_equal_generated(gen):
    rng = np.random.default_rng(0)
    th = gen.theta_nominal
    f = {name: gen.fast(name) for name in ("M", "N", "psi", "psi_jac")}
    for _ in range(200):
        x = rng.uniform([-1.7, -1.57, -20, -20], [1.7, 1.57, 20, 20])
        tau = rng.uniform(-0.45, 0.45, 2)
        q, qdot = x[:2], x[2:]
        for name, ours, theirs in (
                ("M", ref.phantom_M(q, th), f["M"](q, th)[0]),
                ("N", ref.phantom_N(q, qdot, th), f["N"](q, qdot, th)[0]),
                ("psi", ref.phantom_psi(x, tau, th), f["psi"](x, tau, th)[0]),
                ("psi_jac", ref.phantom_psi_jac(x, tau, th), f["psi_jac"](x, tau, th)[0])):
            assert_close(ours, theirs, 1e-12, np.max(np.abs(theirs)), f"{name} at x = {x}")


def test_model_independent_of_generated(gen):
    """Not only the generated code: the thesis's printed N (4.6–4.7) and central differences."""
    rng = np.random.default_rng(1)
    th = gen.theta_nominal
    x = rng.uniform([-1.7, -1.57, -20, -20], [1.7, 1.57, 20, 20], (50, 4))
    N = np.array([ref.phantom_N(xi[:2], xi[2:], th) for xi in x])
    assert_close(N, thesis_N(x[:, :2], x[:, 2:], th), 1e-12, np.max(np.abs(N)), "N vs (4.6–4.7)")
    h, tau, dt = 1e-5, np.array([0.1, -0.2]), 1e-3     # FD error seen ≤ 2e-10
    for xi in x:
        x_next, Phi = ref.rk4_step(xi, tau, dt, th)
        fd = np.column_stack([(ref.rk4_step(xi + h * e, tau, dt, th)[0]
                               - ref.rk4_step(xi - h * e, tau, dt, th)[0]) / (2 * h)
                              for e in np.eye(4)])
        assert_close(Phi, fd, 1e-8, 1.0, f"RK4 Φ vs central differences at {xi}")


def _step_inputs(gen, sc, seed=0):
    """Control-step inputs at :data:`SAMPLES` of a generated test-a run, formed as
    ``closed_loop_sim`` forms them (state after the previous sample, z = q + σ_v v)."""
    n, lay = gen.n, gen.manifest["layouts"]
    chunk, n_sub = lay["chunk"], lay["n_sub"]
    t = np.arange(chunk) * sc.data["dt"]
    x_d, qddot_d = sc.reference(t)
    rng = np.random.default_rng(seed)
    v, w = rng.standard_normal((n, chunk)), rng.standard_normal((n * n_sub, chunk))
    ctrl, th = sc.ctrl_vector(lay["ctrl"], n), gen.theta_nominal
    s0 = initial_state(gen, sc, x_d[:, 0])
    s_all, _ = gen.fast("closed_loop_sim_lyapunov")(s0, x_d, qddot_d, v, w, ctrl, th, th)
    cases = []
    for k in SAMPLES:
        s, st, i = (s0 if k == 0 else s_all[:, k - 1]), {}, 0
        for name, size in lay["loop_state"]:
            st[name] = s[i:i + size]
            i += size
        cases.append({"z": st["x"][:n] + np.sqrt(sc.data["r_var"]) * v[:, k],
                      "x_hat": st["x_hat"], "P": st["P"].reshape(2 * n, 2 * n, order="F"),
                      "aux": st["aux"], "x_d": x_d[:, k], "qddot_d": qddot_d[:, k],
                      "tau_prev": st["tau_prev"],
                      "K_prev": st["K_prev"].reshape(n, 2 * n, order="F"),
                      "ctrl": ctrl, "theta": th})
    return cases


def _compare_step(gen, case, what):
    ours = ref.control_step_lyapunov(**case)
    theirs = gen.fast("control_step_lyapunov")(*case.values())
    for name, a, b in zip(OUTPUTS, ours, theirs):
        b = b[0] if name == "status" else b
        assert_close(a, b, 1e-10, max(np.max(np.abs(b)), 1e-300), f"{what}: {name}")
    return ours


def test_control_step_equals_generated(gen, scenario):
    statuses = {_compare_step(gen, case, f"sample {k}")[-1]
                for k, case in zip(SAMPLES, _step_inputs(gen, scenario))}
    assert 0.0 in statuses


def test_control_step_gain_guard(gen, scenario):
    case = _step_inputs(gen, scenario)[-1]
    on_target = dict(case, z=case["x_hat"][:2], x_d=case["x_hat"])   # f = 0 after correction
    out = _compare_step(gen, on_target, "f = 0")
    assert int(out[-1]) & ref.GUARDED
    assert np.array_equal(np.hstack(out[5:7]), case["K_prev"])      # previous gain kept


def test_control_step_saturated_and_nan_measurement(gen, scenario):
    case = _step_inputs(gen, scenario)[-1]
    far = dict(case, x_d=case["x_d"] + np.array([0.5, -0.5, 0, 0]))
    assert int(_compare_step(gen, far, "far from x_d")[-1]) & ref.SATURATED
    bad = dict(case, z=np.array([np.nan, case["z"][1]]))
    out = _compare_step(gen, bad, "NaN measurement")
    assert int(out[-1]) & ref.SKIPPED
    assert np.array_equal(out[0], case["x_hat"])      # prediction only: x_post = x̂


def test_python_loop_equals_closed_loop_sim(gen, scenario):
    run = run_seed(gen, scenario, "lyapunov", seed=3)
    loop = ref.python_loop_run(gen, scenario, law="lyapunov", seed=3)
    for name, expected in (("x", run.x), ("x_post", run.x_hat), ("tau", run.tau),
                           ("Kp", run.Kp), ("Kd", run.Kd)):
        assert_close(loop[name], expected, 1e-9, np.max(np.abs(expected)), name)
    assert np.array_equal(loop["status"], run.status)
