"""Spatial algebra by blocks: the :class:`Transform` products against the dense 6 × 6 Plücker
matrices they replace, and the articulated-body algorithm against the LDLᵀ solve with M.

Pinocchio checks CRBA, RNEA and ABA on every fixture (``test_zoo``); these check the pieces
and the instruction counts that are the point of them.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from itogen.symbolic.dynamics import spatial
from itogen.symbolic.dynamics.models import from_urdf
from itogen.symbolic.dynamics.models.kinematic_tree import GRAVITY, build_tree
from itogen.symbolic.dynamics.models.urdf import read_urdf
from itogen.symbolic.stochastic import sde
from tests.helpers import robot_urdf, workspace

#: A rotation with no zero entry, and a snapped URDF's 90° turn about x (exact zeros and ones).
ROTATIONS = {
    "general": np.array([[0.36, 0.48, -0.8], [-0.8, 0.6, 0.0], [0.48, 0.64, 0.6]]),
    "snapped": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
}


def _plucker(E, r):
    """X = [[E, 0], [−E[r]×, E]] as a dense 6 × 6 (Featherstone 2.24)."""
    E = ca.SX(E)
    return ca.vertcat(ca.horzcat(E, ca.SX.zeros(3, 3)), ca.horzcat(-E @ spatial.skew(r), E))


def _dense_transform(joint, q):
    """λX_i as the product of two dense Plücker matrices: the joint's motion after the tree's
    placement."""
    X_tree = _plucker(joint.rotation.T, ca.SX(joint.translation))
    if joint.kind is spatial.JointKind.PRISMATIC:
        X_joint = _plucker(ca.SX.eye(3), ca.SX(joint.axis) * q)
    else:
        X_joint = _plucker(spatial.rotation_about(joint.axis, q).T, ca.SX.zeros(3))
    return X_joint @ X_tree


def _joint(kind, rotation):
    return spatial.Joint("j", -1, rotation, np.array([0.1, -0.2, 0.333]),
                         np.array([0.0, 0.6, 0.8]), kind)


def _dm(expr, q, value):
    return np.array(ca.Function("f", [q], [expr])(value))


@pytest.mark.parametrize("rotation", sorted(ROTATIONS))
@pytest.mark.parametrize("kind", [spatial.JointKind.REVOLUTE, spatial.JointKind.PRISMATIC])
def test_block_transform_equals_the_dense_plucker_product(kind, rotation):
    joint, q = _joint(kind, ROTATIONS[rotation]), ca.SX.sym("q")
    X, dense = spatial.transform(joint, q), _dense_transform(joint, q)
    rng = np.random.default_rng(3)
    m, f = rng.normal(size=6), rng.normal(size=6)
    L = rng.normal(size=(6, 6))
    inertia = L @ L.T
    for value in (0.0, 0.7, -2.4):
        Xd = _dm(dense, q, value)
        assert np.allclose(_dm(X.motion(ca.SX(m)), q, value).ravel(), Xd @ m, atol=1e-13)
        assert np.allclose(_dm(X.force_back(ca.SX(f)), q, value).ravel(), Xd.T @ f, atol=1e-13)
        back = _dm(X.inertia_back(ca.SX(inertia)), q, value)
        assert np.allclose(back, Xd.T @ inertia @ Xd, atol=1e-13)
        assert np.array_equal(back, back.T)


@pytest.mark.parametrize("name", ["panda_arm", "ur5_robot", "chain_prismatic"])
def test_articulated_body_algorithm_equals_the_solve_with_m_and_psi_takes_the_leaner(name):
    ws = workspace(from_urdf(robot_urdf(name))).flat_view()
    x, tau, theta, _ = sde.psi_expression(ws)
    by_aba, by_ldlt = (sde.forward_dynamics(ws, x[:ws.n], x[ws.n:], tau, theta, articulated=art)
                       for art in (True, False))
    both = ca.Function("both", [x, tau, theta], [by_aba, by_ldlt], {"cse": True})
    rng, n = np.random.default_rng(0), ws.n
    for _ in range(10):
        a, b = (np.array(c).ravel() for c in both(
            np.r_[rng.uniform(-2, 2, n), rng.uniform(-2, 2, n)], rng.uniform(-5, 5, n),
            ws.model.param_nominal))
        assert np.max(np.abs(a - b)) <= 1e-12 * max(1, np.max(np.abs(b)))
    count = [ca.Function("f", [x, tau, theta], [ca.vertcat(x[n:], e)], {"cse": True})
             .n_instructions() for e in (by_aba, by_ldlt)]
    assert ws.function("psi").n_instructions() == min(count), count


def test_a_reduced_model_has_no_articulated_body_algorithm():
    """With mimic joints the reduced M⁻¹ is not the tree's ABA: psi keeps the solve with M."""
    model = from_urdf(robot_urdf("mimic_chain"))
    assert model.forward_dynamics is None
    assert from_urdf(robot_urdf("panda_arm")).forward_dynamics is not None


def _expected_psi_jac(tree) -> np.ndarray:
    """psi_jac's nonzeros as the tree gives them: [0, 1; P, P] with P_ij when a joint k moves
    with both i and j (is an ancestor or descendant of each, or one of them). Column j of ∂F/∂q
    is empty where joint j turns the whole tree about the vertical: a revolute joint on the fixed
    root whose axis is parallel to gravity (the Panda's first joint, Baxter's s0's)."""
    n = len(tree.joints)
    ancestors = []
    for j in tree.joints:
        ancestors.append(({j.parent} | ancestors[j.parent]) if j.parent >= 0 else set())
    related = np.array([[i == j or i in ancestors[j] or j in ancestors[i] for j in range(n)]
                        for i in range(n)])
    P = (related.astype(int) @ related.astype(int)) > 0
    Pq = P.copy()
    for j, joint in enumerate(tree.joints):
        axis = joint.rotation @ joint.axis
        if (joint.parent < 0 and joint.kind is not spatial.JointKind.PRISMATIC
                and not np.cross(axis, GRAVITY).any()):
            Pq[:, j] = False
    return np.block([[np.zeros((n, n), bool), np.eye(n, dtype=bool)], [Pq, P]])


@pytest.mark.parametrize("name", ["panda_arm", "solo", "allegro_right_hand", "baxter_arms"])
def test_psi_jac_holds_only_the_nonzeros_of_the_tree(name):
    """No stored zero: psi_jac's sparsity is the tree's (a hand's fingers, a quadruped's legs
    and Baxter's two arms do not couple), so the EKF's products skip the rest."""
    path, options = robot_urdf(name), {"fix_inertia": name == "allegro_right_hand"}
    jac = workspace(from_urdf(path, **options)).function("psi_jac").sparsity_out(0)
    stored = ca.DM(jac, 1).full() != 0
    expected = _expected_psi_jac(build_tree(read_urdf(path), **options))
    assert np.array_equal(stored, expected), (stored.sum(), expected.sum())
