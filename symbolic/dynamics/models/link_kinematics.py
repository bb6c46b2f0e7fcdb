"""Forward kinematics of a URDF's links in SX: each link frame's world orientation and origin at
q, by the same body frames the energies use (:func:`.urdf_energy.body_frames`), through q's
mimic map, and a link's placement and Jacobian as CasADi Functions of q (what the force at a
link, F̂ = (Jᵀ)⁺ τ̂_ext, and the contact scenario's surface need). A link fixed to the root has
a constant pose."""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca

from itogen.symbolic.dynamics.algebra import CASADI
from itogen.symbolic.dynamics.lagrangian import ModelError, RobotModel
from itogen.symbolic.dynamics.models.urdf_energy import body_frames

if TYPE_CHECKING:
    from itogen.symbolic.dynamics.models.kinematic_tree import KinematicTree


def link_names(tree: KinematicTree) -> tuple[str, ...]:
    """Every link of the tree: those fixed to the root, then each moving body's."""
    return tuple(placed.link.name for placed in tree.root_links) + tuple(
        placed.link.name for body in tree.bodies for placed in body)


def link_pose(tree: KinematicTree):
    """``pose(link, q) -> (R, p)``: the link frame's world orientation (3 × 3) and origin (3)
    in SX at the SX column q (the model's q, mimic joints following it)."""
    where = {placed.link.name: (-1, placed) for placed in tree.root_links}
    where |= {placed.link.name: (b, placed) for b, body in enumerate(tree.bodies)
              for placed in body}

    def pose(link: str, q):
        if link not in where:
            raise ModelError(f"no link {link!r} in {tree.description.name!r}; its links: "
                             + ", ".join(where))
        b, placed = where[link]
        R_f, p_f = ca.SX(placed.rotation), ca.SX(placed.translation)
        if b < 0:
            return R_f, p_f
        q_full = tree.coordinates.full(ca.vertsplit(q))
        R_b, p_b, _, _ = body_frames(CASADI, tree, q_full, [0.0] * len(tree.joints))[b]
        R_b = ca.vertcat(*(ca.horzcat(*row) for row in R_b))
        return R_b @ R_f, ca.vertcat(*p_b) + R_b @ p_f

    return pose


def vee(S):
    """The 3-vector of a skew-symmetric 3 × 3 matrix (its antisymmetric part)."""
    return 0.5 * ca.vertcat(S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1])


def frame_jacobian(R, p, q):
    """J = [J_v; J_ω] (6 × n): the frame origin's velocity and the frame's angular velocity,
    both in world axes, per q̇ (Pinocchio's LOCAL_WORLD_ALIGNED), from R(q), p(q) exactly:
    J_v = ∂p/∂q, and column k of J_ω = vee((∂R/∂q_k) Rᵀ)."""
    n = q.numel()
    dR = ca.jacobian(ca.vec(R), q)                      # column-major vec, 9 × n
    cols = [vee(ca.reshape(dR[:, k], 3, 3) @ R.T) for k in range(n)]
    return ca.vertcat(ca.jacobian(p, q), ca.horzcat(*cols) if cols else ca.SX(3, 0))


def link_functions(model: RobotModel, link: str) -> tuple[ca.Function, ca.Function]:
    """``link_pose(q) -> (R, p)`` and ``link_jacobian(q) -> J``: the link frame's world
    orientation and origin, and J = [J_v; J_ω] (6 × n, world axes at the frame's origin, as
    Pinocchio's ``getFrameJacobian(…, LOCAL_WORLD_ALIGNED)``)."""
    both = link_kinematics_function(model, link)
    q = ca.SX.sym("q", model.n)
    R, p, J = both(q)
    return (ca.Function("link_pose", [q], [R, p], ["q"], ["R", "p"]),
            ca.Function("link_jacobian", [q], [J], ["q"], ["J"]))


def link_kinematics_function(model: RobotModel, link: str) -> ca.Function:
    """``link_kinematics(q) -> (R, p, J)`` in one Function: what a force at the link needs."""
    q = ca.SX.sym("q", model.n)
    if model.link_pose is None:
        raise ModelError(f"model {model.name!r} has no link kinematics (a URDF's model has)")
    R, p = model.link_pose(link, q)
    return ca.Function("link_kinematics", [q], [R, p, frame_jacobian(R, p, q)], ["q"],
                       ["R", "p", "J"])
