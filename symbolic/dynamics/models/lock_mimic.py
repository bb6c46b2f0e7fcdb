"""Locked joints and mimic joints: the coordinates a robot's tree keeps, and how q reaches them.

A locked joint becomes a fixed joint at its locked position before the tree walk, as
Pinocchio's ``buildReducedModel`` does. A mimic joint keeps its place in the tree but has no
coordinate of its own: the tree's coordinates are q_full = S q + o, with S the selection and
multiplier matrix and o the offsets, and the reduced system is M = Sᵀ M_full S and
N = Sᵀ N_full(q_full, S q̇) — the tree's generalised forces projected on q by virtual work, as
Pinocchio ≥ 3 with mimic joints gives.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from itogen.symbolic.dynamics.models.robot_description import (
    Joint,
    JointKind,
    RobotDescription,
    RobotDescriptionError,
)


def check_mimics(robot: RobotDescription) -> tuple[RobotDescription, tuple[str, ...]]:
    """``(robot, notes)``: a mimic joint must copy another joint of the robot. A fixed joint's
    ``<mimic>`` is dropped with a note, as Pinocchio and urdfdom ignore it (TALOS's gripper
    has such joints): a fixed joint has no coordinate to copy into."""
    names = {j.name for j in robot.joints}
    notes, joints = [], []
    for j in robot.joints:
        if j.mimic is not None and not j.kind.movable:
            notes.append(f"joint {j.name!r}: a fixed joint; its <mimic> of {j.mimic.joint!r} "
                         "is ignored")
            j = dataclasses.replace(j, mimic=None)
        elif j.mimic is not None and (j.mimic.joint == j.name or j.mimic.joint not in names):
            what = "itself" if j.mimic.joint == j.name else f"{j.mimic.joint!r}, not a joint"
            raise RobotDescriptionError(f"joint {j.name!r}: mimics {what}")
        joints.append(j)
    return dataclasses.replace(robot, joints=tuple(joints)), tuple(notes)


def _rotation(axis, angle: float) -> np.ndarray:
    """Rodrigues: the rotation by ``angle`` [rad] about the unit ``axis``."""
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def fixed_at(joint: Joint, value: float) -> Joint:
    """The movable ``joint`` as a fixed joint at position ``value`` [rad or m]: its origin
    followed by the joint's motion (about the axis, or along it for a prismatic joint)."""
    R, p = joint.rotation, joint.translation
    if joint.kind is JointKind.PRISMATIC:
        p = p + R @ (joint.axis * value)
    else:
        R = R @ _rotation(joint.axis, value)
    return dataclasses.replace(joint, kind=JointKind.FIXED, rotation=R, translation=p,
                               mimic=None)


def _lock_value(joint: Joint, value: float | None) -> float:
    """The locked position [rad or m]: ``value``, inside the joint's limits, or by default the
    middle of its range (±π where a limit is missing: 0 for an unlimited joint)."""
    limited = joint.kind is not JointKind.CONTINUOUS
    lower = joint.lower if limited and joint.lower is not None else None
    upper = joint.upper if limited and joint.upper is not None else None
    if value is None:
        return ((-np.pi if lower is None else lower) + (np.pi if upper is None else upper)) / 2
    value = float(value)
    below = lower is not None and value < lower
    if not np.isfinite(value) or below or (upper is not None and value > upper):
        span = (f"[{'−∞' if lower is None else f'{lower:g}'}, "
                f"{'∞' if upper is None else f'{upper:g}'}]")
        raise RobotDescriptionError.naming(f"{{lock}}: {value:g} is outside joint "
                                           f"{joint.name!r}'s limits {span}")
    return value


def lock_joints(robot: RobotDescription, lock: Mapping[str, float | None]):
    """``(robot, locked)``: the description with each joint of ``lock`` fixed at its value
    (None: the middle of its range) and the joints that mimic it fixed with it; ``locked``
    maps every joint so fixed to its position [rad or m], in the file's order.

    Raises
    ------
    RobotDescriptionError
        An unknown or fixed joint (naming the movable ones), a mimic joint (lock the joint it
        copies), a value outside the joint's limits.
    """
    if not lock:
        return robot, {}
    joints = {j.name: j for j in robot.joints}
    values = {}
    for name, value in lock.items():
        joint = joints.get(name)
        if joint is None or not joint.kind.movable:
            movable = ", ".join(j.name for j in robot.joints if j.kind.movable)
            raise RobotDescriptionError.naming(f"{{lock}}: {name!r} is not a movable joint "
                                               f"(movable joints: {movable})")
        if joint.mimic is not None:
            raise RobotDescriptionError.naming(
                f"{{lock}}: joint {name!r} mimics {joint.mimic.joint!r}; lock that one")
        values[name] = _lock_value(joint, value)
    for j in robot.joints:
        if j.mimic is not None and j.mimic.joint in values:
            values[j.name] = j.mimic.multiplier * values[j.mimic.joint] + j.mimic.offset
    locked = {j.name: values[j.name] for j in robot.joints if j.name in values}
    robot = dataclasses.replace(robot, joints=tuple(
        fixed_at(j, locked[j.name]) if j.name in locked else j for j in robot.joints))
    return robot, locked


@dataclass(frozen=True)
class Coordinates:
    """The tree's coordinates from q: coordinate i is ``multiplier[i]`` · q[``column[i]``] +
    ``offset[i]`` (1, its own column and 0 for a joint that is not a mimic).

    Parameters
    ----------
    n : int
        Length of q.
    column, multiplier, offset : tuples, one entry per movable joint of the tree
    """

    n: int
    column: tuple[int, ...]
    multiplier: tuple[float, ...]
    offset: tuple[float, ...]

    @property
    def identity(self) -> bool:
        """Whether q is the tree's coordinates (no mimic joint)."""
        return self.n == len(self.column)

    def selection(self) -> np.ndarray:
        """S (tree coordinates × n): the multipliers in the columns of the joints copied."""
        S = np.zeros((len(self.column), self.n))
        S[np.arange(len(self.column)), self.column] = self.multiplier
        return S

    def full(self, q: Sequence, *, offset: bool = True) -> Sequence:
        """S q + o of a list of scalars (without o for rates); q itself without mimics."""
        if self.identity:
            return q
        out = []
        for k, s, o in zip(self.column, self.multiplier, self.offset):
            x = q[k] if s == 1.0 else s * q[k]
            out.append(x + o if offset and o != 0.0 else x)
        return out

    def reduce(self, f: Sequence) -> Sequence:
        """Sᵀ f of a list of scalars: each tree coordinate's force on the q it follows."""
        if self.identity:
            return f
        out = [0] * self.n
        for i, (k, s) in enumerate(zip(self.column, self.multiplier)):
            out[k] = out[k] + (f[i] if s == 1.0 else s * f[i])
        return out

    def lift(self, x, *, offset: bool = True):
        """S x + o of an SX column (without o for rates)."""
        if self.identity:
            return x
        return ca.vertcat(*self.full(ca.vertsplit(x), offset=offset))

    def project(self, f):
        """Sᵀ f of an SX column."""
        return f if self.identity else ca.vertcat(*self.reduce(ca.vertsplit(f)))

    def project_matrix(self, M):
        """Sᵀ M S of an SX matrix."""
        if self.identity:
            return M
        S = ca.sparsify(ca.DM(self.selection()))
        return S.T @ M @ S


def coordinates(movable: Sequence[Joint]) -> Coordinates:
    """The tree's coordinates from q for its movable joints (q: those that mimic none, in
    the tree's order).

    Raises
    ------
    RobotDescriptionError
        A mimic of a joint that is fixed or itself a mimic.
    """
    names = [j.name for j in movable if j.mimic is None]
    column = {name: k for k, name in enumerate(names)}
    rows = []
    for j in movable:
        if j.mimic is None:
            rows.append((column[j.name], 1.0, 0.0))
            continue
        leader = j.mimic.joint
        if leader not in column:
            what = ("itself a mimic joint" if any(m.name == leader for m in movable)
                    else "a fixed joint")
            raise RobotDescriptionError(f"joint {j.name!r}: mimics {leader!r}, {what}")
        rows.append((column[leader], float(j.mimic.multiplier), float(j.mimic.offset)))
    return Coordinates(len(names), *(tuple(r) for r in zip(*rows)))


def mimic_record(movable: Sequence[Joint]) -> dict:
    """The manifest's entry: each mimic joint with the joint it copies, multiplier, offset."""
    return {j.name: {"joint": j.mimic.joint, "multiplier": j.mimic.multiplier,
                     "offset": j.mimic.offset} for j in movable if j.mimic is not None}
