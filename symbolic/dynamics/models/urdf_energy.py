"""The energies T, V of a kinematic tree over a math namespace (:mod:`symbolic.dynamics.algebra`).

T and V written once, by forward kinematics on lists of scalars, so that CasADi evaluates them
for the energy function and sympy differentiates them independently (Euler–Lagrange): the
twin that checks CRBA/RNEA of :mod:`symbolic.dynamics.models.kinematic_tree` for small robots. θ is
read through the tree's :class:`~symbolic.dynamics.models.kinematic_tree.ThetaLayout`, and q mapped
to the tree's coordinates (mimic joints: :class:`~symbolic.dynamics.models.lock_mimic.Coordinates`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from itogen.symbolic.dynamics.spatial import JointKind

if TYPE_CHECKING:
    from itogen.symbolic.dynamics.models.kinematic_tree import KinematicTree


def _mm(A, B):
    return [[sum(A[i][k] * B[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def _mv(A, v):
    return [sum(A[i][k] * v[k] for k in range(3)) for i in range(3)]


def _add(a, b):
    return [x + y for x, y in zip(a, b)]


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _rodrigues(m, axis, angle):
    c, s = m.cos(angle), m.sin(angle)
    x, y, z = (float(v) for v in axis)
    return [[c + x * x * (1 - c), x * y * (1 - c) - z * s, x * z * (1 - c) + y * s],
            [y * x * (1 - c) + z * s, c + y * y * (1 - c), y * z * (1 - c) - x * s],
            [z * x * (1 - c) - y * s, z * y * (1 - c) + x * s, c + z * z * (1 - c)]]


def _const(A):
    return [[float(v) for v in row] for row in np.asarray(A)]


def body_frames(m, tree: KinematicTree, q, qdot):
    """World orientation, origin, angular and linear velocity of every moving body."""
    frames = []
    eye, zero = _const(np.eye(3)), [0.0, 0.0, 0.0]
    for i, j in enumerate(tree.joints):
        R_p, p_p, w_p, v_p = frames[j.parent] if j.parent >= 0 else (eye, zero, zero, zero)
        R_joint = _mm(R_p, _const(j.rotation))             # joint frame in the world
        axis_w = _mv(R_joint, [float(a) for a in j.axis])
        p = _add(p_p, _mv(R_p, [float(t) for t in j.translation]))
        if j.kind is JointKind.PRISMATIC:
            p = _add(p, [a * q[i] for a in axis_w])
            R, w = R_joint, w_p
            v = _add(_add(v_p, _cross(w_p, _add(p, [-x for x in p_p]))),
                     [a * qdot[i] for a in axis_w])
        else:
            R = _mm(R_joint, _rodrigues(m, j.axis, q[i]))
            w = _add(w_p, [a * qdot[i] for a in axis_w])
            v = _add(v_p, _cross(w_p, _add(p, [-x for x in p_p])))
        frames.append((R, p, w, v))
    return frames


def _link_terms(tree: KinematicTree, th):
    """Per massive link: (body, mass, com in the body frame, I_c in body axes) from θ."""
    for b, placed, slots in tree.massive_links():
        m_, c, (xx, xy, xz, yy, yz, zz) = slots.read(th)
        R, p = placed.rotation, placed.translation
        Rc = _const(R @ placed.link.inertial.rotation)
        RcT = [[Rc[k][i] for k in range(3)] for i in range(3)]
        I = _mm(_mm(Rc, [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]), RcT)
        yield b, m_, _add(_mv(_const(R), c), [float(t) for t in p]), I


def energies(tree: KinematicTree, gravity):
    """``kinetic, potential, friction`` of the robot as RobotModel takes them.

    Parameters
    ----------
    tree : KinematicTree
        The robot's bodies and θ layout.
    gravity : 3 floats
        [m/s²] in the root frame.
    """

    coords = tree.coordinates

    def kinetic(m, q, qdot, th):
        frames = body_frames(m, tree, coords.full(q), coords.full(qdot, offset=False))
        T = 0
        for b, mass, c, I in _link_terms(tree, th):
            R, _, w, v = frames[b]
            rc = _mv(R, c)
            vc = _add(v, _cross(w, rc))
            wb = [sum(R[k][i] * w[k] for k in range(3)) for i in range(3)]    # Rᵀ ω
            T = T + 0.5 * mass * sum(x * x for x in vc) + 0.5 * sum(
                wb[i] * I[i][j] * wb[j] for i in range(3) for j in range(3))
        return T

    def potential(m, q, th):
        frames = body_frames(m, tree, coords.full(q), [0] * len(tree.joints))
        V = 0
        for b, mass, c, _ in _link_terms(tree, th):
            R, p, _, _ = frames[b]
            cw = _add(p, _mv(R, c))
            V = V - mass * sum(g * x for g, x in zip(gravity, cw))
        return V

    def friction(m, q, qdot, th):
        v = coords.full(qdot, offset=False)
        return coords.reduce([th[k] * v[i] for i, k in enumerate(tree.layout.damping)])

    return kinetic, potential, friction
