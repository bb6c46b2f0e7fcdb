"""A link's placement and Jacobian as CasADi Functions of q: the kinematics the force at a link
needs (F̂ = (Jᵀ)⁺ τ̂_ext) and the contact scenario's surface uses."""

from __future__ import annotations

import casadi as ca

from itogen.symbolic.lagrangian import ModelError, RobotModel
from itogen.symbolic.models.link_kinematics import frame_jacobian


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
