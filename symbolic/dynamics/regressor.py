"""The joint-torque regressor of a kinematic tree: τ = Y(q, q̇, q̈) π + Y_f(q̇) φ.

π holds ten standard parameters per moving body, in Pinocchio's order
(``Inertia.toDynamicParameters``): (m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz),
the inertia about the body frame's origin. A body is a movable joint's child link with the
links fixed to it merged in (:func:`~itogen.symbolic.dynamics.models.kinematic_tree.build_tree`),
so π is what ``pinocchio.computeJointTorqueRegressor`` multiplies (the dynamics are linear in
them: Atkeson, An & Hollerbach 1986). φ holds three friction
parameters per joint of q, f = f_v q̇ + f_c tanh(q̇/v_ε) + f_o.

Both are derived once from the tree that gives M and N: the RNEA
(:func:`~itogen.symbolic.dynamics.spatial.rnea`, Featherstone Table 5.1) is linear in each body's
spatial inertia, and the spatial inertia is linear in π, so Y = ∂τ/∂π is exact and free of π.
π from itogen's θ (mass, centre of mass, inertia about the centre of mass; §10) is
:func:`standard_parameters_function`, through the same body inertias as M and N.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from itogen.symbolic.dynamics import spatial
from itogen.symbolic.dynamics.models.kinematic_tree import GRAVITY, KinematicTree, body_inertias

#: A body's standard parameters, Pinocchio's order, after ``<link name>.``.
PI_FIELDS = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")
#: A joint's friction parameters, after ``<joint name>.``: f_v q̇ + f_c tanh(q̇/v_ε) + f_o.
FRICTION_FIELDS = ("f_v", "f_c", "f_o")
#: The tanh width v_ε [rad/s or m/s] of the dry friction, as `itogen force` takes it.
V_EPS = 0.01


def inertia_matrix(pi):
    """I_o (3 × 3, symmetric) of the ten parameters ``pi`` (SX or DM)."""
    xx, xy, yy, xz, yz, zz = (pi[k] for k in range(4, 10))
    return ca.vertcat(ca.horzcat(xx, xy, xz), ca.horzcat(xy, yy, yz), ca.horzcat(xz, yz, zz))


def spatial_inertia_of(pi):
    """The body-frame spatial inertia [[I_o, [h]×], [[h]×ᵀ, m 1]] (Featherstone 2.63 with
    h = m c and I_o = I_c + m [c]×[c]×ᵀ) of the ten parameters ``pi``: linear in them."""
    H = spatial.skew(ca.vertcat(pi[1], pi[2], pi[3]))
    return ca.vertcat(ca.horzcat(inertia_matrix(pi), H), ca.horzcat(H.T, pi[0] * ca.SX.eye(3)))


def _parameters_of(inertia):
    """The ten parameters of a 6 × 6 body-frame spatial inertia (the inverse of
    :func:`spatial_inertia_of`)."""
    H = inertia[0:3, 3:6]
    return ca.vertcat(inertia[5, 5], H[2, 1], H[0, 2], H[1, 0], inertia[0, 0], inertia[0, 1],
                      inertia[1, 1], inertia[0, 2], inertia[1, 2], inertia[2, 2])


def standard_names(tree: KinematicTree) -> list[str]:
    """π's names, ``<body's link>.<field>`` of :data:`PI_FIELDS`, the bodies in the tree's
    order (a movable joint's child link names its body)."""
    return [f"{body[0].link.name}.{field}" for body in tree.bodies for field in PI_FIELDS]


def friction_names(tree: KinematicTree) -> list[str]:
    """φ's names, ``<joint>.<field>`` of :data:`FRICTION_FIELDS`, joint by joint in q's order."""
    return [f"{j.name}.{field}" for j in tree.q_joints for field in FRICTION_FIELDS]


def standard_parameters_function(tree: KinematicTree) -> ca.Function:
    """``standard_parameters(θ) → π``: each body's merged links moved to its frame and summed,
    as M and N sum them (:func:`~itogen.symbolic.dynamics.models.kinematic_tree.body_inertias`);
    θ's damping entries do not enter."""
    theta = ca.SX.sym("theta", len(tree.layout.names))
    inertias = body_inertias(tree, ca.vertsplit(theta))
    pi = ca.vertcat(*(_parameters_of(inertia) for inertia in inertias))
    return ca.Function("standard_parameters", [theta], [pi], ["theta"], ["pi"])


def regressor_function(tree: KinematicTree, gravity=GRAVITY) -> ca.Function:
    """``regressor(q, q̇, q̈) → Y``, n × 10·(bodies): τ of the rigid bodies is Y π.

    The tree's joints are lifted from q as M and N lift them (a mimic joint follows the joint
    it copies; a locked joint is fixed), and τ is projected back on q.
    """
    n, n_tree, coords = tree.n, len(tree.joints), tree.coordinates
    q, qdot, qddot = (ca.SX.sym(name, n) for name in ("q", "qdot", "qddot"))
    pi = ca.SX.sym("pi", 10 * n_tree)
    inertias = [spatial_inertia_of(pi[10 * b:10 * b + 10]) for b in range(n_tree)]
    tau = spatial.rnea(tree.joints, inertias, coords.lift(q), coords.lift(qdot, offset=False),
                       coords.lift(qddot, offset=False), gravity)        # Featherstone 5.1
    Y = ca.jacobian(coords.project(tau), pi)
    if ca.depends_on(Y, pi):                    # a guard on the linearity the module relies on
        raise AssertionError("the RNEA is not linear in the spatial inertias")
    return ca.Function("regressor", [q, qdot, qddot], [Y], ["q", "qdot", "qddot"], ["Y"])


def friction_regressor_function(n: int, v_eps: float = V_EPS) -> ca.Function:
    """``friction_regressor(q̇) → Y_f``, n × 3n: joint j's columns (q̇_j, tanh(q̇_j/v_ε), 1) in
    its row, so that Y_f φ = f_v q̇ + f_c tanh(q̇/v_ε) + f_o."""
    if not v_eps > 0:
        raise ValueError(f"v_eps must be > 0 [rad/s], got {v_eps!r}")
    qdot = ca.SX.sym("qdot", n)
    Y = ca.SX.zeros(n, 3 * n)
    for j in range(n):
        Y[j, 3 * j:3 * j + 3] = ca.horzcat(qdot[j], ca.tanh(qdot[j] / v_eps), 1)
    return ca.Function("friction_regressor", [qdot], [Y], ["qdot"], ["Y_f"])


def nominal_friction(tree: KinematicTree) -> np.ndarray:
    """φ as the URDF gives it: f_v its ``damping`` (with a mimic joint's folded into the joint
    it copies, ratio² · damping: the diagonal of Sᵀ D S, as N projects it), f_c its ``friction``
    (dry; a mimic joint's own is not carried over), f_o 0."""
    S = np.asarray(tree.coordinates.selection(), float)
    damping = np.array([j.damping or 0.0 for j in tree.movable], float)
    viscous = np.diag(S.T @ np.diag(damping) @ S)
    return np.array([value for j, f_v in zip(tree.q_joints, viscous, strict=True)
                     for value in (f_v, j.friction or 0.0, 0.0)], float)


def full_regressor_function(tree: KinematicTree, gravity=GRAVITY,
                            v_eps: float = V_EPS) -> ca.Function:
    """``full_regressor(q, q̇, q̈) → W``, n × (10·bodies + 3n): τ = W p with p = (π, φ), the
    rigid bodies' regressor beside the joints' friction regressor."""
    n = tree.n
    q, qdot, qddot = (ca.SX.sym(name, n) for name in ("q", "qdot", "qddot"))
    Y = regressor_function(tree, gravity)(q, qdot, qddot)
    Y_f = friction_regressor_function(n, v_eps)(qdot)
    return ca.Function("full_regressor", [q, qdot, qddot], [ca.horzcat(Y, Y_f)],
                       ["q", "qdot", "qddot"], ["W"])
