"""``itogen derive``'s printable M and N: a URDF's at its inertial values, rounded, equal to
the generated model to the printed digits; every stage reported."""

from __future__ import annotations

import numpy as np
import sympy as sp

from itogen.symbolic.codegen.workspace import Workspace
from itogen.symbolic.dynamics.models import from_urdf, load_model
from itogen.symbolic.dynamics.printing import DIGITS, DROP, estimated_seconds, printable
from tests.helpers import Recorder, robot_urdf


def test_numeric_form_equals_the_model_to_its_printed_digits():
    """At random states, the printed (rounded, small terms dropped) M and N equal the CasADi
    model's to what 6 digits and a 1e-7 drop allow."""
    model = from_urdf(robot_urdf("double_pendulum"))
    steps = Recorder()
    d = printable(model, numeric=True, steps=steps)
    assert steps.done == steps.plans[-1] == 1 + 3 + 2        # derive, M's upper triangle, N
    assert d.theta == [] and not (d.M.free_symbols | d.N.free_symbols) - set(d.q + d.qdot)
    ws = Workspace(model)
    M_fn, N_fn = ws.function("M"), ws.function("N")
    M_sp = sp.lambdify([d.q], d.M, "numpy")
    N_sp = sp.lambdify([d.q, d.qdot], d.N, "numpy")
    rng = np.random.default_rng(3)
    tolerance = 5 * 10.0 ** -DIGITS + 10 * DROP
    for _ in range(20):
        q, qd = rng.uniform(-3, 3, 2), rng.uniform(-2, 2, 2)
        M = np.array(M_fn(q, model.param_nominal))
        N = np.array(N_fn(q, qd, model.param_nominal)).ravel()
        np.testing.assert_allclose(M_sp(q), M, rtol=0, atol=tolerance * np.abs(M).max())
        np.testing.assert_allclose(np.ravel(N_sp(q, qd)), N, rtol=0,
                                   atol=tolerance * np.abs(N).max())
    np.testing.assert_array_equal(np.array(d.M.T - d.M, dtype=object) == 0, True)


def test_exact_form_keeps_the_parameters():
    """A model written by hand prints exactly, in θ, every entry simplified on its own."""
    d = printable(load_model("phantom_omni"), numeric=False, steps=(steps := Recorder()))
    assert steps.done == 1 + 4 + 2
    assert {str(s) for s in d.M.free_symbols} >= {"alpha_6", "q_3"}


def test_estimate_grows_with_the_joints():
    assert estimated_seconds(3) < estimated_seconds(4) < estimated_seconds(6)
