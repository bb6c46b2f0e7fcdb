"""The joint-torque regressor (symbolic/dynamics/regressor.py) against Pinocchio's
``computeJointTorqueRegressor`` and against itogen's own M q̈ + N, on packaged and fixture URDFs
(a tree, two-armed Baxter and four-legged Solo, among them), at random states in the limits.

The robots with mimic joints are left out of the Pinocchio comparison: Pinocchio's regressor has
no mimic columns to compare with (their bodies still pass the M q̈ + N test).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from itogen.runtime.model.checks_urdf import pinocchio_model
from itogen.symbolic.dynamics.models.kinematic_tree import build_tree
from itogen.symbolic.dynamics.models.urdf import from_urdf, read_urdf
from itogen.symbolic.dynamics.regressor import (
    FRICTION_FIELDS,
    PI_FIELDS,
    friction_names,
    friction_regressor_function,
    nominal_friction,
    regressor_function,
    spatial_inertia_of,
    standard_names,
    standard_parameters_function,
)
from tests.helpers import pinocchio_q, robot_urdf, tree_states

pin = pytest.importorskip("pinocchio")

#: Against Pinocchio: serial arms, a prismatic chain, and two trees (Baxter's two arms, Solo's
#: four legs on a fixed base).
PINOCCHIO = ("double_pendulum", "ur5_robot", "panda_arm", "chain_prismatic", "kinova", "xarm7",
             "baxter_arms", "solo")
#: Against M q̈ + N: the above and a robot with mimic joints.
OWN = (*PINOCCHIO, "mimic_chain")
N_STATES = 10
TOL = 1e-12


@pytest.fixture(scope="module", params=PINOCCHIO)
def pinocchio_pair(request):
    path = str(robot_urdf(request.param))
    tree = build_tree(read_urdf(path))
    return tree, pinocchio_model(path)


def test_regressor_equals_pinocchios(pinocchio_pair):
    """Y at random states equals ``computeJointTorqueRegressor`` entry by entry to 1e-12 of its
    largest entry (Pinocchio's π per joint is the same ten numbers in the same order)."""
    tree, pm = pinocchio_pair
    assert pm.nv == tree.n
    assert [pm.names[i] for i in range(1, pm.njoints)] == [j.name for j in tree.joints]
    Y_fun, data = regressor_function(tree), pm.createData()
    for q, v, a in zip(*tree_states(tree, N_STATES, seed=0), strict=True):
        ours = np.array(Y_fun(q, v, a))
        theirs = pin.computeJointTorqueRegressor(pm, data, pinocchio_q(pm, q), v, a)
        assert ours.shape == theirs.shape
        assert np.max(np.abs(ours - theirs)) <= TOL * max(np.max(np.abs(theirs)), 1.0)


def test_standard_parameters_are_pinocchios(pinocchio_pair):
    """π of the URDF's θ equals Pinocchio's ``toDynamicParameters`` of each joint's inertia."""
    tree, pm = pinocchio_pair
    pi = np.array(standard_parameters_function(tree)(tree.layout.nominal)).ravel()
    theirs = np.concatenate([pm.inertias[i].toDynamicParameters() for i in range(1, pm.njoints)])
    np.testing.assert_allclose(pi, theirs, rtol=0, atol=1e-12 * np.max(np.abs(theirs)))


@pytest.mark.parametrize("name", OWN)
def test_regressor_times_parameters_is_m_qdd_plus_n(name):
    """Y π + Y_f φ, with π from θ and φ the URDF's damping (the plant has no dry friction), is
    itogen's own M(q) q̈ + N(q, q̇) to 1e-12 of the terms' size."""
    path = robot_urdf(name)
    tree, model = build_tree(read_urdf(path)), from_urdf(path)
    pi = np.array(standard_parameters_function(tree)(tree.layout.nominal)).ravel()
    phi = nominal_friction(tree)
    phi[1::3] = 0.0
    Y_fun, Yf_fun = regressor_function(tree), friction_regressor_function(tree.n)
    for q, v, a in zip(*tree_states(tree, N_STATES, seed=1), strict=True):
        M, N = model.M(q), np.asarray(model.N(q, v)).ravel()
        expected = M @ a + N
        got = np.array(Y_fun(q, v, a)) @ pi + np.array(Yf_fun(v)) @ phi
        scale = max(np.max(np.abs(M @ a)), np.max(np.abs(N)), 1.0)
        assert np.max(np.abs(got - expected)) <= TOL * scale


def test_names_and_shapes_follow_the_tree():
    tree = build_tree(read_urdf(robot_urdf("double_pendulum")))
    names = standard_names(tree)
    assert regressor_function(tree).size_out(0) == (tree.n, len(names))
    assert len(names) == 10 * len(tree.joints) == len(set(names))
    assert names[:len(PI_FIELDS)] == [f"{tree.bodies[0][0].link.name}.{f}" for f in PI_FIELDS]
    assert friction_names(tree)[:3] == [f"{tree.q_joints[0].name}.{f}" for f in FRICTION_FIELDS]
    assert friction_regressor_function(tree.n).size_out(0) == (tree.n, 3 * tree.n)


def test_friction_regressor_is_the_friction_law():
    """Y_f φ = f_v q̇ + f_c tanh(q̇/v_ε) + f_o, joint by joint."""
    v, v_eps = np.array([0.3, -0.004, 0.0]), 0.01
    phi = np.array([0.5, 0.2, 0.01, 1.0, 0.3, -0.02, 0.1, 0.4, 0.03])
    got = np.array(friction_regressor_function(3, v_eps)(v)) @ phi
    f_v, f_c, f_o = phi[0::3], phi[1::3], phi[2::3]
    np.testing.assert_allclose(got, f_v * v + f_c * np.tanh(v / v_eps) + f_o, rtol=1e-15)


def test_spatial_inertia_of_parameters_is_featherstones():
    """The spatial inertia of (m, m c, I_o) is Featherstone's of (m, c, I_c) with
    I_o = I_c + m [c]×[c]×ᵀ (the parallel-axis theorem)."""
    from itogen.symbolic.dynamics.spatial import skew, spatial_inertia

    m, c = 1.7, np.array([0.1, -0.2, 0.05])
    I_c = np.array([[0.02, 0.001, -0.002], [0.001, 0.03, 0.0005], [-0.002, 0.0005, 0.025]])
    C = np.array(ca.evalf(skew(ca.DM(c))))
    I_o = I_c + m * C @ C.T
    pi = [m, *(m * c), I_o[0, 0], I_o[0, 1], I_o[1, 1], I_o[0, 2], I_o[1, 2], I_o[2, 2]]
    ours = np.array(ca.evalf(spatial_inertia_of(ca.DM(pi))))
    theirs = np.array(ca.evalf(spatial_inertia(m, ca.DM(c), ca.DM(I_c))))
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-15)


def test_a_non_positive_tanh_width_is_refused():
    with pytest.raises(ValueError, match="v_eps"):
        friction_regressor_function(2, 0.0)
