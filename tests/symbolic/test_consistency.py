"""Physical consistency by construction (symbolic/identification/consistency.py): every
log-Cholesky θ is a real body, every real body (the URDFs') is one θ, the log-det divergence is
zero only at its prior, and π goes back to a URDF ``<inertial>``."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from itogen.symbolic.dynamics.models.kinematic_tree import build_tree
from itogen.symbolic.dynamics.models.urdf import read_urdf
from itogen.symbolic.dynamics.regressor import standard_parameters_function
from itogen.symbolic.identification.consistency import (
    log_cholesky_of,
    log_det_divergence,
    parameters_of_log_cholesky,
    pseudo_inertia,
    urdf_inertial_of,
)
from tests.helpers import pi_of_theta, robot_urdf


def _bodies(name):
    """The URDF's bodies with mass: their π (body frame)."""
    tree = build_tree(read_urdf(robot_urdf(name)))
    pi = np.array(standard_parameters_function(tree)(tree.layout.nominal)).reshape(-1, 10)
    return [p for p in pi if p[0] > 0]


def _inertia_about_com(pi):
    return urdf_inertial_of(pi)[2]


@given(st.lists(st.floats(-2, 2), min_size=10, max_size=10))
def test_every_theta_is_a_real_body(theta):
    """Mass > 0, and the inertia about the centre of mass positive definite and within the
    triangle inequality (I_xx + I_yy ≥ I_zz for its principal moments)."""
    pi = pi_of_theta(theta)
    assert pi[0] > 0
    moments = np.linalg.eigvalsh(_inertia_about_com(pi))
    scale = max(moments.max(), 1e-300)
    assert moments.min() > -1e-12 * scale
    assert moments[0] + moments[1] >= moments[2] - 1e-12 * scale


@pytest.mark.parametrize("name", ["ur5_robot", "panda_arm", "double_pendulum"])
def test_every_urdf_body_is_one_theta(name):
    """π → θ → π is the identity to 1e-12 on each body of the URDF."""
    for pi in _bodies(name):
        back = pi_of_theta(log_cholesky_of(pi))
        np.testing.assert_allclose(back, pi, rtol=0, atol=1e-12 * np.max(np.abs(pi)))


def test_a_body_outside_the_triangle_inequality_is_refused():
    pi = np.array([1.0, 0, 0, 0, 1.0, 0, 1.0, 0, 0, 3.0])        # I_zz > I_xx + I_yy
    assert np.linalg.eigvalsh(np.array(ca.evalf(pseudo_inertia(ca.DM(pi))))).min() < 0
    with pytest.raises(ValueError, match="smallest eigenvalue"):
        log_cholesky_of(pi)


def test_the_divergence_is_zero_at_its_prior_only_and_flat_there():
    pi0 = _bodies("ur5_robot")[2]
    J0 = np.array(ca.evalf(pseudo_inertia(ca.DM(pi0))))
    THETA = ca.SX.sym("theta", 10)
    D = ca.Function("D", [THETA], [log_det_divergence(pseudo_inertia(
        parameters_of_log_cholesky(THETA)), J0)])
    grad = ca.Function("g", [THETA], [ca.gradient(D(THETA), THETA)])
    theta0 = log_cholesky_of(pi0)
    assert abs(float(D(theta0))) < 1e-12
    assert np.max(np.abs(np.array(grad(theta0)))) < 1e-9
    rng = np.random.default_rng(3)
    for _ in range(20):
        assert float(D(theta0 + rng.normal(0, 0.1, 10))) > 0


def test_urdf_inertial_goes_back_to_the_links_numbers():
    """On the double pendulum (one link a body, inertial axes not rotated) the URDF's mass,
    centre of mass and inertia come back from π."""
    tree = build_tree(read_urdf(robot_urdf("double_pendulum")))
    for pi, body in zip(_bodies("double_pendulum"), tree.bodies, strict=True):
        inertial = body[0].link.inertial
        m, c, I_c = urdf_inertial_of(pi)
        xx, xy, xz, yy, yz, zz = inertial.inertia
        assert m == pytest.approx(inertial.mass, rel=1e-14)
        np.testing.assert_allclose(c, inertial.com, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(I_c, [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]], rtol=0,
                                   atol=1e-12 * abs(zz + xx + yy))
    with pytest.raises(ValueError, match="mass"):
        urdf_inertial_of(np.zeros(10))
