"""Exciting trajectories (symbolic/identification/excitation.py): the Fourier series and its
derivatives, rest at both ends, and the D-optimal NLP solved by IPOPT on the double pendulum,
against a random series of the same amplitude, with the limits checked between the samples."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from itogen.symbolic.dynamics.models.kinematic_tree import build_tree
from itogen.symbolic.dynamics.models.urdf import read_urdf
from itogen.symbolic.dynamics.regressor import (
    friction_names,
    friction_regressor_function,
    nominal_friction,
    regressor_function,
    standard_names,
    standard_parameters_function,
)
from itogen.symbolic.identification.base_parameters import base_parameters, stacked
from itogen.symbolic.identification.excitation import (
    FourierSeries,
    Limits,
    condition_number,
    excitation_nlp,
)
from tests.helpers import robot_urdf

SERIES = FourierSeries(n=2, harmonics=4, period=5.0)


def test_the_series_derivatives_are_the_time_derivatives_and_it_is_periodic():
    x, q0, t = ca.SX.sym("x", SERIES.size), ca.SX.sym("q0", 2), ca.SX.sym("t")
    q, qd, qdd = SERIES.function()(x, q0, t)
    check = ca.Function("d", [x, q0, t], [ca.jacobian(q, t) - qd, ca.jacobian(qd, t) - qdd])
    rng = np.random.default_rng(0)
    for _ in range(5):
        xv, q0v, tv = rng.normal(size=SERIES.size), rng.normal(size=2), rng.uniform(0, 5)
        for residual in check(xv, q0v, tv):
            assert np.max(np.abs(np.array(residual))) < 1e-12
        at_0 = SERIES.function()(xv, q0v, 0.0)
        at_T = SERIES.function()(xv, q0v, SERIES.period)
        for a, b in zip(at_0, at_T, strict=True):
            np.testing.assert_allclose(np.array(a), np.array(b), atol=1e-12)


def test_rest_constraints_mean_rest_at_the_start():
    x = _rest_projection(np.random.default_rng(1).normal(size=SERIES.size))
    np.testing.assert_allclose(np.array(ca.evalf(SERIES.rest(ca.DM(x)))).ravel(), 0, atol=1e-12)
    _, qd, qdd = SERIES.function()(x, np.zeros(2), 0.0)
    assert np.max(np.abs(np.array(qd))) < 1e-12 and np.max(np.abs(np.array(qdd))) < 1e-12


@pytest.fixture(scope="module")
def pendulum():
    """The double pendulum's base regressor (friction included) and torque Functions."""
    tree = build_tree(read_urdf(robot_urdf("double_pendulum")))
    Y, Yf = regressor_function(tree), friction_regressor_function(tree.n)
    rng = np.random.default_rng(0)
    q, v, a = (rng.uniform(-1, 1, (60, 2)) * s for s in (1, 2, 5))
    base = base_parameters(np.hstack([stacked(Y, q, v, a), stacked(Yf, v)]),
                           standard_names(tree) + friction_names(tree))
    pi = np.array(standard_parameters_function(tree)(tree.layout.nominal)).ravel()
    phi = nominal_friction(tree)
    qs, vs, acc = (ca.SX.sym(s, 2) for s in ("q", "v", "a"))
    full = ca.horzcat(Y(qs, vs, acc), Yf(vs))
    Y_b = ca.Function("Y_b", [qs, vs, acc], [full[:, list(base.independent)]])
    tau = ca.Function("tau", [qs, vs, acc], [full @ ca.DM(np.concatenate([pi, phi]))])
    return Y_b, tau


def _rest_projection(x):
    """x moved to rest at both ends: Σ_l a_jl = 0 and Σ_l l b_jl = 0 through the first harmonic."""
    a, b = SERIES.split(np.array(x, float))
    a[:, 0] -= a.sum(axis=1)
    b[:, 0] -= b @ np.arange(1, SERIES.harmonics + 1)
    return np.concatenate([a.ravel(), b.ravel()])


def test_the_d_optimal_series_excites_better_than_a_random_one_within_its_limits(pendulum):
    """IPOPT's series keeps the positions, speeds and torques within the limits (margins
    included) at 4× the NLP's samples, rests at both ends, and its scaled condition number is
    below that of a random series scaled to the same largest excursion."""
    Y_b, tau = pendulum
    limits = Limits(lower=[-1.0, -1.0], upper=[1.0, 1.0], velocity=[3.0, 3.0],
                    effort=[1.0, 1.0], margin=0.1)
    q0 = np.zeros(2)
    problem, bounds = excitation_nlp(SERIES, q0, Y_b, tau, limits, samples=40)
    options = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
               "ipopt.max_iter": 300}
    solver = ca.nlpsol("excite", "ipopt", problem, options)
    start = _rest_projection(np.random.default_rng(2).normal(0, 0.2, SERIES.size))
    result = solver(x0=start, **bounds)
    assert solver.stats()["success"], solver.stats()["return_status"]
    x = np.array(result["x"]).ravel()

    fine = np.linspace(0, SERIES.period, 161)
    traj = SERIES.function().map(len(fine))(x, q0, fine)
    q, qd, qdd = (np.array(v) for v in traj)
    torques = np.array(tau.map(len(fine))(q, qd, qdd))
    assert np.all(np.abs(q) <= 1.0) and np.all(np.abs(qd) <= 3.0)
    assert np.all(np.abs(torques) <= 1.0)
    assert np.max(np.abs(qd[:, [0, -1]])) < 1e-8 and np.max(np.abs(qdd[:, [0, -1]])) < 1e-8

    def cond_of(xv):
        q_, qd_, qdd_ = (np.array(v) for v in SERIES.function().map(len(fine))(xv, q0, fine))
        return condition_number(stacked(Y_b, q_.T, qd_.T, qdd_.T)), np.max(np.abs(q_))

    optimal, excursion = cond_of(x)
    random_x = _rest_projection(np.random.default_rng(5).normal(size=SERIES.size))
    _, random_excursion = cond_of(random_x)
    random, _ = cond_of(random_x * excursion / random_excursion)
    assert optimal < random, (optimal, random)
