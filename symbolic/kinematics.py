"""A link's placement and Jacobian as CasADi Functions of q: the kinematics the force at a link
needs (F̂ = (Jᵀ)⁺ τ̂_ext) and the contact scenario's surface uses."""

from __future__ import annotations

import casadi as ca

from symbolic.lagrangian import ModelError, RobotModel
from symbolic.models.link_kinematics import frame_jacobian


def link_functions(model: RobotModel, link: str) -> tuple[ca.Function, ca.Function]:
    """``link_pose(q) -> (R, p)`` and ``link_jacobian(q) -> J``: the link frame's world
    orientation and origin, and J = [J_v; J_ω] (6 × n, world axes at the frame's origin, as
    Pinocchio's ``getFrameJacobian(…, LOCAL_WORLD_ALIGNED)``)."""
    if model.link_pose is None:
        raise ModelError(f"model {model.name!r} has no link kinematics (a URDF's model has)")
    q = ca.SX.sym("q", model.n)
    R, p = model.link_pose(link, q)
    pose = ca.Function("link_pose", [q], [R, p], ["q"], ["R", "p"])
    jac = ca.Function("link_jacobian", [q], [frame_jacobian(R, p, q)], ["q"], ["J"])
    return pose, jac
