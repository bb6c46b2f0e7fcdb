"""The registry seam: a new observer is one module plus one registration.

The toy below — an α-β observer, x̂⁺ = x̂ + [α I; (β/Δ) I](z − q̂), predicted by one RK4 step of
psi — is everything a new observer needs: its math, its ``ctrl`` keys, its spec. Registered,
it gets its loops generated and compiled, its keys in the manifest's ``ctrl`` layout, in the
scenario schema and in the CLI's ``--observer`` choices, and ``itogen simulate`` runs it.
"""

from __future__ import annotations

import threading

import casadi as ca
import numpy as np
import pytest

from itogen.symbolic.control.loop_specs import (
    Correction,
    CtrlKey,
    CtrlShape,
    ObserverSpec,
    SpecError,
)
from itogen.symbolic.control.registry import REGISTRY
from itogen.symbolic.kernels import JOINTS, SCALAR, STATE, THETA, kernel
from itogen.symbolic.stochastic.observers.common import measurement_is_finite, rk4

# -- the toy observer: this block is all that adding it took -----------------------------------


@kernel("x_post", "skipped")
def alpha_beta_correct(ws, z: JOINTS, x_hat: STATE, dt: SCALAR, alpha: SCALAR, beta: SCALAR):
    n = ws.n
    ok = measurement_is_finite(z)
    r = ca.if_else(ok, z - x_hat[:n], ca.SX.zeros(n))
    return x_hat + ca.vertcat(alpha * r, beta / dt * r), 1 - ok


@kernel("x_next")
def alpha_beta_predict(ws, x_post: STATE, tau: JOINTS, dt: SCALAR, theta: THETA):
    return rk4(lambda y: ws.function("psi")(y, tau, theta), x_post, dt)


def _correct(ws, step):
    x_post, skipped = alpha_beta_correct(ws)(step.z, step.x_hat, step.p["dt"],
                                             step.p["ab_alpha"], step.p["ab_beta"])
    return Correction(x_post, step.P, step.aux, skipped)


def _propagate(ws, step, x_post, P_post, tau):
    return alpha_beta_predict(ws)(x_post, tau, step.p["dt"], step.theta), P_post


TOY = ObserverSpec(
    name="alpha-beta", doc="α-β observer with a model prediction (a test's toy)",
    correct=_correct, propagate=_propagate, suffix="_ab", on_request=True, laws=("fixed",),
    ctrl=(CtrlKey("ab_alpha", CtrlShape.SCALAR, "", "position gain α",
                  scenario="alpha_beta.alpha", rule="positive", default=0.5),
          CtrlKey("ab_beta", CtrlShape.SCALAR, "", "velocity gain β",
                  scenario="alpha_beta.beta", rule="positive", default=0.1)),
    functions=lambda ws: [alpha_beta_correct(ws), alpha_beta_predict(ws)])

# -- end of the toy ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def registered():
    """The toy, registered for this module's tests."""
    with REGISTRY.registered(TOY):
        yield


@pytest.fixture(scope="module")
def toy_folder(registered, tmp_path_factory):
    """planar_arm_2 generated with the toy registered and asked for."""
    from itogen.symbolic.codegen.workspace import GenerateOptions, Workspace
    from itogen.symbolic.codegen.writer import generate_model
    from itogen.symbolic.dynamics.models import planar_arm

    ws = Workspace(planar_arm(2), GenerateOptions(observers=("alpha-beta",)))
    return generate_model(ws, tmp_path_factory.mktemp("toy"))


def test_registered_observer_is_generated_with_its_keys(toy_folder):
    import json

    manifest = json.loads((toy_folder / "manifest.json").read_text())
    functions = manifest["functions"]
    assert {"control_step_fixed_ab", "closed_loop_sim_fixed_ab", "alpha_beta_correct",
            "alpha_beta_predict"} <= set(functions)
    assert "control_step_lyapunov_ab" not in functions          # its spec: laws=("fixed",)
    assert manifest["layouts"]["ctrl"][-2:] == [["ab_alpha", 1], ["ab_beta", 1]]
    assert ["fixed", "alpha-beta", "fixed_ab"] in manifest["layouts"]["loops"]
    step = functions["control_step_fixed_ab"]["inputs"]
    assert [p["name"] for p in step] == ["z", "x_hat", "P", "aux", "x_d", "qddot_d",
                                         "tau_prev", "K_prev", "ctrl", "theta"]


def test_registered_observer_reaches_schema_cli_and_simulate(toy_folder):
    from itogen.runtime.cli import build_parser
    from itogen.runtime.control.simulate import simulate
    from itogen.runtime.core.loader import read_manifest
    from itogen.runtime.core.scenario import control_schema, default_scenario

    schema = control_schema()
    assert schema["alpha_beta"] == {"alpha": ("float", "positive"),
                                    "beta": ("float", "positive")}
    assert "alpha-beta" in schema["observer"][1]
    observer = next(a for a in build_parser()._subparsers._group_actions[0]
                    .choices["simulate"]._actions if a.dest == "observer")
    assert "alpha-beta" in observer.choices
    sc = default_scenario(read_manifest(toy_folder), str(toy_folder), duration=2.0)
    assert sc.data["alpha_beta"] == {"alpha": 0.5, "beta": 0.1}      # the spec's defaults
    sc.data["sigma_w"] = [1e-3, 1e-3]    # Test A's torque noise: fixed gains α, β suit it
    toy = simulate(sc, "fixed", observer="alpha-beta", seeds=1, model=str(toy_folder),
                   executor="serial", progress=False)
    ekf = simulate(sc, "fixed", seeds=1, model=str(toy_folder), executor="serial",
                   progress=False)
    assert toy["diverged"] == 0
    # It tracks (the reference swings 0.3 rad) through its own estimate, not the EKF's.
    assert max(toy["rms_position"]["mean"]) < 0.01
    assert max(toy["rms_observer_position"]["mean"]) < 1e-3
    assert toy["rms_observer_position"] != ekf["rms_observer_position"]


def test_a_registered_block_unregisters():
    other = ObserverSpec(name="other", doc="", correct=_correct, propagate=_propagate)
    with REGISTRY.registered(other):
        assert "other" in REGISTRY.observer_names()
    assert "other" not in REGISTRY.observers


def test_registry_refuses_a_second_spec_of_a_name_and_a_key_declared_differently():
    with pytest.raises(SpecError, match="registered already"):
        REGISTRY.register(REGISTRY.observer("cd-ekf"))
    clash = ObserverSpec(name="clash", doc="", correct=_correct, propagate=_propagate,
                         ctrl=(CtrlKey("dt", CtrlShape.SCALAR, "ms", "another sample time"),))
    with pytest.raises(SpecError, match="'dt' is declared twice, differently"):
        REGISTRY.register(clash)
    assert "clash" not in REGISTRY.observers


def test_workspaces_in_threads_keep_their_own_mode():
    """Flat and structured builds in two threads at once: each workspace gets its own form
    (there is no module-global mode to race on)."""
    from itogen.symbolic.codegen.workspace import Workspace
    from itogen.symbolic.control import control_step
    from itogen.symbolic.dynamics.models import planar_arm

    model = planar_arm(5, lengths=[0.3] * 5, masses=[1.0] * 5)
    results = {}

    def build(flat):
        results[flat] = control_step.control_step_function(Workspace(model, flat=flat), "fixed")

    threads = [threading.Thread(target=build, args=(flat,)) for flat in (False, True)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results[False].find_functions() and not results[True].find_functions()
    rng = np.random.default_rng(0)
    args = [rng.uniform(-0.1, 0.1, results[True].sparsity_in(i).shape)
            for i in range(results[True].n_in())]
    for a, b in zip(results[False].call(args), results[True].call(args)):
        assert np.allclose(np.array(a), np.array(b), rtol=1e-12, atol=1e-12)
