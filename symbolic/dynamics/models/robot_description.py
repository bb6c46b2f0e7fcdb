"""A fixed-base robot as a file describes it, whatever the format: links, joints, inertials.

A reader (:mod:`symbolic.dynamics.models.urdf`) fills these types and has checked what only the file
can tell (numbers, element names); :func:`symbolic.dynamics.models.kinematic_tree.build_tree` then
checks the tree and builds the model. Poses are a rotation R (child axes in parent axes) and a
translation p [m] (child origin in parent axes), as URDF's and MJCF's origins are.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from itogen.symbolic.dynamics.lagrangian import ModelError
from itogen.symbolic.dynamics.spatial import JointKind

__all__ = ["INERTIA_KEYS", "Inertial", "Joint", "JointKind", "Link", "Mimic",
           "RobotDescription", "RobotDescriptionError", "Source"]

#: The six independent numbers of a symmetric inertia matrix, in this order.
INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


class RobotDescriptionError(ModelError):
    """A robot the toolchain cannot take (one line naming the link or joint); a reader's own
    errors (:class:`~symbolic.dynamics.models.urdf.UrdfError`) derive from it."""


def _frozen(values, shape) -> np.ndarray:
    """A read-only float copy of ``values`` with the given shape."""
    array = np.array(values, dtype=float).reshape(shape)
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class Inertial:
    """A link's mass properties.

    Parameters
    ----------
    mass : float
        [kg].
    com : 3 floats
        Centre of mass [m] in the link frame (the inertial frame's origin).
    rotation : 3 × 3 array
        The inertial frame's axes in the link frame.
    inertia : 6 floats
        ``ixx ixy ixz iyy iyz izz`` [kg·m²] about the centre of mass, in the inertial
        frame's axes (:data:`INERTIA_KEYS`).
    """

    mass: float = 0.0
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    inertia: np.ndarray = field(default_factory=lambda: np.zeros(6))

    def __post_init__(self):
        object.__setattr__(self, "com", _frozen(self.com, 3))
        object.__setattr__(self, "rotation", _frozen(self.rotation, (3, 3)))
        object.__setattr__(self, "inertia", _frozen(self.inertia, 6))

    @property
    def massive(self) -> bool:
        """Whether the link has mass or inertia (then θ holds its numbers)."""
        return self.mass > 0 or bool(np.any(self.inertia != 0))

    @property
    def matrix(self) -> np.ndarray:
        """The 3 × 3 inertia [kg·m²] about the centre of mass, inertial axes."""
        xx, xy, xz, yy, yz, zz = self.inertia
        return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


@dataclass(frozen=True, eq=False)
class Link:
    """A rigid body of the robot: its name and mass properties (none: a massless frame)."""

    name: str
    inertial: Inertial = field(default_factory=Inertial)


@dataclass(frozen=True)
class Mimic:
    """A joint that copies another: its position is ``multiplier`` · (the position of
    ``joint``) + ``offset`` [rad or m], as URDF's ``<mimic>`` says."""

    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True, eq=False)
class Joint:
    """A joint from link ``parent`` to link ``child``.

    Parameters
    ----------
    name : str
    kind : JointKind
    parent, child : str
        Link names.
    rotation, translation : 3 × 3 array, 3 floats
        The joint frame's pose in the parent link's frame (R; p [m]).
    axis : 3 floats
        Unit axis in the joint frame (ignored for a fixed joint).
    lower, upper : float or None
        Position limits [rad or m]; None: unbounded (the model's box is then ±π). A
        continuous joint has none.
    effort : float or None
        Effort limit [N·m or N]; None or ≤ 0: none.
    velocity : float or None
        Speed limit [rad/s or m/s]; None or ≤ 0: none (an exciting trajectory keeps within it).
    damping : float
        Viscous friction [N·m·s/rad or N·s/m]; θ holds it.
    friction : float
        Coulomb friction [N·m or N]; not modelled (a note says so when it is not 0).
    mimic : Mimic or None
        The joint this one copies; then it has no coordinate of its own.
    """

    name: str
    kind: JointKind
    parent: str
    child: str
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axis: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    lower: float | None = None
    upper: float | None = None
    effort: float | None = None
    velocity: float | None = None
    damping: float = 0.0
    friction: float = 0.0
    mimic: Mimic | None = None

    def __post_init__(self):
        object.__setattr__(self, "rotation", _frozen(self.rotation, (3, 3)))
        object.__setattr__(self, "translation", _frozen(self.translation, 3))
        object.__setattr__(self, "axis", _frozen(self.axis, 3))


@dataclass(frozen=True)
class Source:
    """Where a description came from: ``format`` ("URDF"), the file's ``path`` and the
    ``sha256`` of its bytes (the manifest records the file's name and hash)."""

    format: str
    path: str
    sha256: str


@dataclass(frozen=True, eq=False)
class RobotDescription:
    """A robot as read from a file: its links and joints in the file's order, and what its
    reader changed in the file's rotations (``rotation_snaps``: :func:`~symbolic.dynamics.
    models.urdf.rotation_snaps`; empty: nothing)."""

    name: str
    links: tuple[Link, ...]
    joints: tuple[Joint, ...]
    source: Source
    rotation_snaps: dict = field(default_factory=dict)
