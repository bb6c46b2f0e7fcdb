"""A loaded model's dynamics by the names a user looks for (a new user tried
``fast("forward_dynamics")`` and got an AttributeError): each against the generated function
it is built on and against the others, and the planar arm's against its textbook closed form."""

from __future__ import annotations

import numpy as np
import pytest

import itogen
from itogen.runtime.model.checks import planar2_closed_form


@pytest.fixture(scope="module")
def arm():
    return itogen.load("planar_arm_2", groups=("dynamics",))


def test_forward_and_inverse_dynamics_invert_each_other(arm):
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, qdot, tau = rng.uniform(-1, 1, (3, arm.n))
        qddot = arm.forward_dynamics(q, qdot, tau)
        np.testing.assert_allclose(arm.inverse_dynamics(q, qdot, qddot), tau, atol=1e-12)
        psi = np.asarray(arm.psi(np.r_[q, qdot], tau, arm.theta_nominal)).ravel()
        np.testing.assert_array_equal(qddot, psi[arm.n:])


def test_the_named_terms_are_the_textbook_arms(arm):
    """M symmetric positive definite, N = the planar arm's closed form, gravity = N(q, 0)."""
    rng = np.random.default_rng(8)
    q, qdot = rng.uniform(-1, 1, (2, arm.n))
    M_ref, N_ref = planar2_closed_form(q[None], qdot[None], arm.theta_nominal)
    M = arm.mass_matrix(q)
    np.testing.assert_allclose(M, M_ref[0], rtol=1e-12)
    assert np.linalg.eigvalsh(M).min() > 0
    np.testing.assert_allclose(arm.bias_forces(q, qdot), N_ref[0], rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(arm.gravity(q), arm.bias_forces(q, np.zeros(arm.n)))
    heavier = arm.theta_nominal * 1.5
    assert not np.allclose(arm.mass_matrix(q, heavier), M)      # θ is passed through


def test_fast_says_where_the_named_dynamics_are(arm):
    with pytest.raises(AttributeError, match=r"'forward_dynamics' of model 'planar_arm_2' is "
                                             r"a method, gen\.forward_dynamics"):
        arm.fast("forward_dynamics")
    with pytest.raises(AttributeError, match="its dynamics by name: mass_matrix, bias_forces"):
        arm.fast("inertia")
