"""Spatial algebra and the recursive algorithms of a fixed-base kinematic tree, in SX.

Featherstone, *Rigid Body Dynamics Algorithms* (2008): 6-vectors [ω; v] (angular first) in
body coordinates, Plücker transforms ``X`` from a parent's to a child's coordinates (applied
by their 3 × 3 blocks, :class:`Transform`), CRBA for M(q) (ch. 6), RNEA for the bias forces
(ch. 5), the articulated-body algorithm for forward dynamics (ch. 7). The tree is a list of
:class:`Joint` in depth-first order (a parent before its children), as
:mod:`symbolic.dynamics.models.kinematic_tree` gives it.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import casadi as ca
import numpy as np


class JointKind(enum.Enum):
    """How a joint moves its child: about its axis (revolute, continuous: the same motion,
    unbounded), along it (prismatic), or not at all (fixed)."""

    REVOLUTE = "revolute"
    CONTINUOUS = "continuous"
    PRISMATIC = "prismatic"
    FIXED = "fixed"

    @property
    def movable(self) -> bool:
        """Whether the joint has a coordinate in q."""
        return self is not JointKind.FIXED


@dataclass(frozen=True)
class Joint:
    """A movable joint and the body it moves.

    ``parent``: index of the parent joint's body (−1: the fixed root). ``rotation``,
    ``translation``: the joint frame's pose in the parent body's frame (the URDF origin).
    ``axis``: unit axis in the joint frame; ``kind``: a movable :class:`JointKind`
    (prismatic: along the axis, revolute or continuous: about it).
    """

    name: str
    parent: int
    rotation: np.ndarray
    translation: np.ndarray
    axis: np.ndarray
    kind: JointKind

    def __post_init__(self):
        if not self.kind.movable:
            raise ValueError(f"joint {self.name!r}: a {self.kind.value} joint is not a body's "
                             "joint (merge its child into the body above)")


def skew(v):
    """[v]× (3 × 3) of a 3-vector, so that skew(a) @ b = a × b."""
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]),
                      ca.horzcat(-v[1], v[0], 0))


def rotation_about(axis, angle):
    """Rodrigues: the rotation by ``angle`` about the unit ``axis`` (numeric)."""
    a = ca.SX(np.asarray(axis, float))
    K = skew(a)
    return ca.SX.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K)


def motion_subspace(joint: Joint):
    """S: [axis; 0] for a revolute joint, [0; axis] for a prismatic one."""
    a, z = ca.SX(joint.axis), ca.SX.zeros(3)
    return ca.vertcat(z, a) if joint.kind is JointKind.PRISMATIC else ca.vertcat(a, z)


def spatial_inertia(mass, com, inertia_com):
    """I = [[I_c + m[c]×[c]×ᵀ, m[c]×], [m[c]×ᵀ, m 1]] about the body origin (Featherstone 2.63)."""
    C = skew(com)
    return ca.vertcat(ca.horzcat(inertia_com + mass * C @ C.T, mass * C),
                      ca.horzcat(mass * C.T, mass * ca.SX.eye(3)))


def cross_motion(v, m):
    """v ×ₘ m for 6-vectors [ω; v]."""
    w, u = v[:3], v[3:]
    return ca.vertcat(ca.cross(w, m[:3]), ca.cross(w, m[3:]) + ca.cross(u, m[:3]))


def cross_force(v, f):
    """v ×f f = −(v ×ₘ)ᵀ f."""
    w, u = v[:3], v[3:]
    return ca.vertcat(ca.cross(w, f[:3]) + ca.cross(u, f[3:]), ca.cross(w, f[3:]))


def rnea(joints, inertias, q, qdot, qddot, gravity):
    """Inverse dynamics τ = M q̈ + C q̇ + g (RNEA, Featherstone Table 5.1), base acceleration
    −gravity (gravity a 3-vector in the root frame)."""
    n = len(joints)
    X = [transform(j, q[i]) for i, j in enumerate(joints)]
    S = [motion_subspace(j) for j in joints]
    a0 = ca.vertcat(ca.SX.zeros(3), -ca.SX(gravity))
    v, a, f = [None] * n, [None] * n, [None] * n
    for i, j in enumerate(joints):
        vJ = S[i] * qdot[i]
        v[i] = vJ if j.parent < 0 else X[i].motion(v[j.parent]) + vJ
        a[i] = (X[i].motion(a0 if j.parent < 0 else a[j.parent]) + S[i] * qddot[i]
                + cross_motion(v[i], vJ))
        f[i] = inertias[i] @ a[i] + cross_force(v[i], inertias[i] @ v[i])
    tau = [None] * n
    for i in reversed(range(n)):
        tau[i] = ca.dot(S[i], f[i])
        if joints[i].parent >= 0:
            f[joints[i].parent] = f[joints[i].parent] + X[i].force_back(f[i])
    return ca.vertcat(*tau)


def crba(joints, inertias, q):
    """M(q) by the composite-rigid-body algorithm (Featherstone Table 6.2)."""
    n = len(joints)
    X = [transform(j, q[i]) for i, j in enumerate(joints)]
    S = [motion_subspace(j) for j in joints]
    Ic = list(inertias)
    for i in reversed(range(n)):
        p = joints[i].parent
        if p >= 0:
            Ic[p] = Ic[p] + X[i].inertia_back(Ic[i])
    M = ca.SX.zeros(n, n)
    for i in range(n):
        F = Ic[i] @ S[i]
        M[i, i] = ca.dot(S[i], F)
        j = i
        while joints[j].parent >= 0:
            F = X[j].force_back(F)
            j = joints[j].parent
            M[i, j] = M[j, i] = ca.dot(F, S[j])
    return M


@dataclass(frozen=True)
class Transform:
    """λX_i as its parts: X = [[E, 0], [−E[r]×, E]] with E (3 × 3) rotating the parent's
    coordinates to the child's and r the child's origin in the parent's. Applied by its blocks
    (Featherstone 2.24 and its transpose), not as a 6 × 6 product: a URDF's r is a number, and
    E's zeros (a snapped rotation times one about a unit axis) drop out of every product."""

    E: ca.SX
    r: ca.SX

    def motion(self, m):
        """X m of a motion [ω; v] in the parent's coordinates."""
        w = m[:3]
        return ca.vertcat(self.E @ w, self.E @ (m[3:] - ca.cross(self.r, w)))

    def force_back(self, f):
        """Xᵀ f: a force [n; f] in the child's coordinates, in the parent's."""
        g = self.E.T @ f[3:]
        return ca.vertcat(self.E.T @ f[:3] + ca.cross(self.r, g), g)

    def inertia_back(self, I):
        """Xᵀ I X of a symmetric 6 × 6 inertia (rigid or articulated) in the child's
        coordinates, in the parent's: its blocks [[A, B], [Bᵀ, C]] turned by E, then moved by
        [r]× = R: [[A' − K − Kᵀ − R C' R, B' + R C'], [·, C']] with K = B' R."""
        E, R = self.E, skew(self.r)
        A, B = _symmetric_congruence(E, I[:3, :3]), E.T @ I[:3, 3:] @ E
        C = _symmetric_congruence(E, I[3:, 3:])
        RC = R @ C
        top = _symmetric_part(A - B @ R - (B @ R).T - RC @ R)
        side = B + RC
        return ca.vertcat(ca.horzcat(top, side), ca.horzcat(side.T, C))


def _symmetric_part(A):
    """A's upper triangle mirrored: the symmetric matrix a product computed in full would
    give, each entry once."""
    out = ca.SX(A.shape[0], A.shape[1])
    for a in range(A.shape[0]):
        for b in range(a, A.shape[1]):
            out[a, b] = out[b, a] = A[a, b]
    return out


def _symmetric_congruence(E, A):
    """Eᵀ A E of a symmetric A, its upper triangle computed."""
    T = A @ E
    out = ca.SX(3, 3)
    for a in range(3):
        for b in range(a, 3):
            out[a, b] = out[b, a] = ca.dot(E[:, a], T[:, b])
    return out


def transform(joint: Joint, q) -> Transform:
    """λX_i, parent-body to joint-body coordinates at joint position ``q``: the joint's
    motion (a rotation about its axis, or a slide along it) after the tree's fixed placement."""
    E_tree, t = ca.SX(joint.rotation.T), ca.SX(joint.translation)
    if joint.kind is JointKind.PRISMATIC:
        return Transform(E_tree, t + ca.SX(joint.rotation @ joint.axis) * q)
    return Transform(rotation_about(joint.axis, q).T @ E_tree, t)


def aba(joints, inertias, q, qdot, tau, gravity):
    """Forward dynamics q̈ = M⁻¹(τ − C q̇ − g) by the articulated-body algorithm (Featherstone
    Table 7.1), base acceleration −gravity: three passes over the tree, no n × n matrix."""
    n = len(joints)
    X = [transform(j, q[i]) for i, j in enumerate(joints)]
    S = [motion_subspace(j) for j in joints]
    v, c, IA, pA = [None] * n, [None] * n, list(inertias), [None] * n
    for i, j in enumerate(joints):
        vJ = S[i] * qdot[i]
        v[i] = vJ if j.parent < 0 else X[i].motion(v[j.parent]) + vJ
        c[i] = ca.SX.zeros(6) if j.parent < 0 else cross_motion(v[i], vJ)
        pA[i] = cross_force(v[i], inertias[i] @ v[i])
    U, D, u = [None] * n, [None] * n, [None] * n
    for i in reversed(range(n)):
        U[i] = IA[i] @ S[i]
        D[i] = ca.dot(S[i], U[i])
        u[i] = tau[i] - ca.dot(S[i], pA[i])
        p = joints[i].parent
        if p >= 0:
            W = U[i] / D[i]
            Ia = _symmetric_part(IA[i] - U[i] @ W.T)
            pa = pA[i] + Ia @ c[i] + U[i] * (u[i] / D[i])
            IA[p] = IA[p] + X[i].inertia_back(Ia)
            pA[p] = pA[p] + X[i].force_back(pa)
    a0 = ca.vertcat(ca.SX.zeros(3), -ca.SX(gravity))
    a, qddot = [None] * n, [None] * n
    for i, j in enumerate(joints):
        a_parent = X[i].motion(a0 if j.parent < 0 else a[j.parent]) + c[i]
        qddot[i] = (u[i] - ca.dot(U[i], a_parent)) / D[i]
        a[i] = a_parent + S[i] * qddot[i]
    return ca.vertcat(*qddot)
