"""A fixed-base robot's kinematic tree, θ layout and RobotModel from a format-neutral description.

:func:`build_tree` takes a :class:`~symbolic.dynamics.models.robot_description.RobotDescription`
(from any reader), repairs or refuses non-physical inertias
(:mod:`symbolic.dynamics.models.inertia`), fixes the locked joints and checks it is one tree with a
single root; fixed joints merge their child links into the moving body above them, and q is the
movable joints depth-first from the root, a link's children in the order of their joint names
(Pinocchio's order), but for mimic joints, which follow the joint they copy
(:mod:`symbolic.dynamics.models.lock_mimic`). :class:`ThetaLayout` is where θ's names are spelled:
per massive link its mass, centre of mass and inertia as the file gives them, per joint its damping.
:func:`build_robot_model` gives M(q) by CRBA and N(q, q̇) by RNEA plus damping
(:mod:`symbolic.dynamics.spatial`), and T, V for the sympy twin
(:mod:`symbolic.dynamics.models.urdf_energy`).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import casadi as ca
import numpy as np

from itogen.symbolic.dynamics import spatial
from itogen.symbolic.dynamics.lagrangian import RobotModel
from itogen.symbolic.dynamics.models import link_kinematics, lock_mimic
from itogen.symbolic.dynamics.models.inertia import InertiaRepair, physical_inertias
from itogen.symbolic.dynamics.models.robot_description import (
    INERTIA_KEYS,
    Joint,
    JointKind,
    Link,
    RobotDescription,
    RobotDescriptionError,
)
from itogen.symbolic.dynamics.models.urdf_energy import energies

GRAVITY = (0.0, 0.0, -9.81)          # [m/s²] along −z of the root frame
#: Default ± box of θ: this fraction of each value.
BOX_FRACTION = 0.1
#: θ's entries per massive link, after ``<link name>.``.
INERTIAL_FIELDS = ("mass", "com_x", "com_y", "com_z", *INERTIA_KEYS)


@dataclass(frozen=True, eq=False)
class BodyLink:
    """A link a moving body carries: the link and its frame's fixed pose in the body frame."""

    link: Link
    rotation: np.ndarray
    translation: np.ndarray


@dataclass(frozen=True)
class InertialSlots:
    """θ indices of one link's mass, centre of mass (x, y, z) and inertia (:data:`INERTIA_KEYS`)."""

    mass: int
    com: tuple[int, int, int]
    inertia: tuple[int, int, int, int, int, int]

    def read(self, theta: Sequence):
        """``(m, [c_x, c_y, c_z], [ixx, …, izz])`` taken from the scalars of θ."""
        return (theta[self.mass], [theta[k] for k in self.com],
                [theta[k] for k in self.inertia])


@dataclass(frozen=True, eq=False)
class ThetaLayout:
    """θ: names, nominal values, the slots of each massive link (by name) and of each movable
    joint's damping (q order)."""

    names: tuple[str, ...]
    nominal: np.ndarray
    inertials: Mapping[str, InertialSlots]
    damping: tuple[int, ...]


@dataclass(frozen=True, eq=False)
class KinematicTree:
    """The checked tree: its movable joints depth-first (mimic joints among them), their
    descriptions, the links each moving body carries, how q gives the joints' coordinates,
    θ's layout, the joints locked [rad or m], the inertias repaired and notes on what is not
    modelled."""

    description: RobotDescription
    joints: tuple[spatial.Joint, ...]
    movable: tuple[Joint, ...]
    bodies: tuple[tuple[BodyLink, ...], ...]
    coordinates: lock_mimic.Coordinates
    layout: ThetaLayout
    notes: tuple[str, ...]
    locked: Mapping[str, float]
    repairs: tuple[InertiaRepair, ...] = ()
    #: The links fixed to the root (the root first), with their pose in the root's frame.
    root_links: tuple[BodyLink, ...] = ()

    @property
    def n(self) -> int:
        """The length of q: the movable joints that mimic none."""
        return self.coordinates.n

    @property
    def q_joints(self) -> tuple[Joint, ...]:
        """The joints of q, in q's order."""
        return tuple(j for j in self.movable if j.mimic is None)

    def massive_links(self) -> Iterator[tuple[int, BodyLink, InertialSlots]]:
        """``(body index, link, its θ slots)`` of every link with mass or inertia, θ order."""
        for b, body in enumerate(self.bodies):
            for placed in body:
                slots = self.layout.inertials.get(placed.link.name)
                if slots is not None:
                    yield b, placed, slots


def build_tree(robot: RobotDescription, *, lock: Mapping[str, float | None] | None = None,
               fix_inertia: bool = False) -> KinematicTree:
    """Check the description and lay out q, the bodies and θ.

    The steps, in order: every link's inertia physical (or repaired, ``fix_inertia``:
    :mod:`symbolic.dynamics.models.inertia`); mimic tags that name a joint; the locked joints made
    fixed (:mod:`symbolic.dynamics.models.lock_mimic`); one parent per link, no loop (a joint from a
    link to itself, a cycle of joints, or a part of the robot cut off from the root: refused
    naming the joints), one root; the depth-first walk from the root that merges fixed
    children and orders the movable joints (Pinocchio's order); at least one movable joint;
    mass in every moving subtree; q, the movable joints that mimic none; θ's layout.

    Parameters
    ----------
    robot : RobotDescription
    lock : mapping of joint name to position [rad or m] or None, optional
        Joints held fixed (None: at the middle of the joint's range).
    fix_inertia : bool
        Repair a non-physical inertia as MuJoCo's ``balanceinertia`` does instead of refusing.

    Raises
    ------
    RobotDescriptionError
        One line naming the link or joint (robot-wide problems start with the file's path).
    """
    robot, repairs = physical_inertias(robot, fix=fix_inertia)
    robot, mimic_notes = lock_mimic.check_mimics(robot)
    robot, locked = lock_mimic.lock_joints(robot, lock or {})
    links = {link.name: link for link in robot.links}
    root, children = _root_and_children(robot, links)
    joints, movable, bodies, root_links = _walk(root, children, links)
    if not joints:
        raise RobotDescriptionError(f"{robot.source.path}: no movable joint (revolute, "
                                    "continuous or prismatic)")
    _check_subtree_mass(joints, bodies, movable)
    notes = tuple(f"joint {j.name!r}: Coulomb friction {j.friction:g} N·m is modelled by "
                  "`itogen force` (f_c tanh(q̇/v_ε)), not by the simulated plant or the "
                  "control laws" for j in movable if j.friction)
    return KinematicTree(description=robot, joints=joints, movable=movable, bodies=bodies,
                         coordinates=lock_mimic.coordinates(movable),
                         layout=theta_layout(bodies, movable),
                         notes=tuple(r.note() for r in repairs) + mimic_notes + notes,
                         locked=MappingProxyType(locked), repairs=repairs,
                         root_links=root_links)


def _root_and_children(robot: RobotDescription, links: Mapping[str, Link]):
    """The root link's name and each link's child joints (by joint name); undefined links,
    self-loops, two parents, loops and other than one root are refused."""
    parent_of: dict[str, Joint] = {}
    children: dict[str, list[Joint]] = {name: [] for name in links}
    for j in robot.joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise RobotDescriptionError(f"joint {j.name!r}: link {end!r} is not defined")
        if j.parent == j.child:
            raise RobotDescriptionError(f"joint {j.name!r} is a loop: link {j.child!r} is its "
                                        "own parent")
        if j.child in parent_of:
            raise RobotDescriptionError(f"link {j.child!r} has two parents (joints "
                                        f"{parent_of[j.child].name!r} and {j.name!r})")
        parent_of[j.child] = j
        children[j.parent].append(j)
    for siblings in children.values():   # Pinocchio's order: urdfdom keeps joints by name
        siblings.sort(key=lambda j: j.name)
    roots = [name for name in links if name not in parent_of]
    _refuse_loops(parent_of, roots)
    if len(roots) != 1:
        what = "several root links: " + ", ".join(roots) if roots else "no link"
        raise RobotDescriptionError(f"{robot.source.path}: {what}")
    return roots[0], children


def _refuse_loops(parent_of: Mapping[str, Joint], roots: Sequence[str]) -> None:
    """Refuse a cycle of joints, naming them from the first in the file's order and whether a
    root is elsewhere (with one parent per link, a link no root reaches climbs into one)."""
    reached, order = set(roots), list(parent_of)         # children in the joints' order
    for start in parent_of:
        path: list[str] = []
        link = start
        while link not in reached and link not in path:
            path.append(link)
            link = parent_of[link].parent
        if link in reached:
            reached.update(path)
            continue
        cycle = path[path.index(link):][::-1]            # each link's parent before it
        first = min(range(len(cycle)), key=lambda k: order.index(cycle[k]))
        cycle = cycle[first:] + cycle[:first]
        joints = ", ".join(repr(parent_of[c].name) for c in cycle)
        chain = " → ".join([parent_of[cycle[0]].parent, *cycle])
        where = (f", not connected to the root link {roots[0]!r}" if len(roots) == 1
                 else "")
        raise RobotDescriptionError(f"joints {joints} form a loop (links {chain}){where}")


def _walk(root: str, children: Mapping[str, list[Joint]], links: Mapping[str, Link]):
    """Depth-first from the root: the movable joints (q order) with their descriptions, and
    per movable joint the links its body carries; a fixed child joins the body above it (or
    the root's links)."""
    joints, movable, bodies = [], [], []
    root_links = [BodyLink(links[root], np.eye(3), np.zeros(3))]
    stack = [(j, -1, np.eye(3), np.zeros(3)) for j in reversed(children[root])]
    while stack:
        j, body, R_b, p_b = stack.pop()
        R_j, p_j = R_b @ j.rotation, R_b @ j.translation + p_b    # in the body's frame
        if j.kind.movable:
            joints.append(spatial.Joint(name=j.name, parent=body, rotation=R_j, translation=p_j,
                                        axis=j.axis, kind=j.kind))
            movable.append(j)
            bodies.append([BodyLink(links[j.child], np.eye(3), np.zeros(3))])
            next_body, R_next, p_next = len(joints) - 1, np.eye(3), np.zeros(3)
        else:
            (bodies[body] if body >= 0 else root_links).append(BodyLink(links[j.child], R_j,
                                                                        p_j))
            next_body, R_next, p_next = body, R_j, p_j
        stack += [(c, next_body, R_next, p_next) for c in reversed(children[j.child])]
    return (tuple(joints), tuple(movable), tuple(tuple(body) for body in bodies),
            tuple(root_links))


def _check_subtree_mass(joints: Sequence[spatial.Joint], bodies, movable) -> None:
    """A movable joint whose subtree has no mass and no inertia makes M singular (but for a
    mimic joint: q does not move it alone)."""
    heavy = [any(placed.link.inertial.massive for placed in body) for body in bodies]
    for i in reversed(range(len(joints))):
        p = joints[i].parent
        if p >= 0:
            heavy[p] = heavy[p] or heavy[i]
    for i, ok in enumerate(heavy):
        if not ok and movable[i].mimic is None:
            raise RobotDescriptionError(f"joint {joints[i].name!r}: the subtree it moves has "
                                        "no mass or inertia (M would be singular)")


def theta_layout(bodies, movable: Sequence[Joint]) -> ThetaLayout:
    """θ: per massive link (bodies in q order) ``<link>.mass``, ``.com_x`` … ``.com_z``,
    ``.ixx`` … ``.izz``; then per movable joint ``<joint>.damping``."""
    names, values, inertials = [], [], {}
    for body in bodies:
        for placed in body:
            link, inertial = placed.link, placed.link.inertial
            if not inertial.massive:
                continue
            k = len(names)
            inertials[link.name] = InertialSlots(mass=k, com=(k + 1, k + 2, k + 3),
                                                 inertia=tuple(range(k + 4, k + 10)))
            names += [f"{link.name}.{key}" for key in INERTIAL_FIELDS]
            values += [inertial.mass, *inertial.com, *inertial.inertia]
    damping = tuple(range(len(names), len(names) + len(movable)))
    names += [f"{j.name}.damping" for j in movable]
    values += [j.damping for j in movable]
    return ThetaLayout(names=tuple(names), nominal=np.array(values, float),
                       inertials=MappingProxyType(inertials), damping=damping)


def body_inertias(tree: KinematicTree, theta: Sequence) -> list:
    """The spatial inertia (SX, 6 × 6, body frame) of every moving body from θ's scalars: each
    merged link's (m, c, I_c) moved to the body frame and summed (Featherstone 2.63)."""
    out = [ca.SX.zeros(6, 6) for _ in tree.bodies]
    for b, placed, slots in tree.massive_links():
        m, c, (xx, xy, xz, yy, yz, zz) = slots.read(theta)
        I = ca.vertcat(ca.horzcat(xx, xy, xz), ca.horzcat(xy, yy, yz), ca.horzcat(xz, yz, zz))
        R, p = placed.rotation, placed.translation
        Rc = R @ placed.link.inertial.rotation             # inertial axes in the body frame
        out[b] = out[b] + spatial.spatial_inertia(m, R @ ca.vertcat(*c) + p, Rc @ I @ Rc.T)
    return out


def _dynamics(tree: KinematicTree, gravity):
    """``dynamics(q, q̇, θ) → (M, bias)``, ``inverse_dynamics(q, q̇, q̈, θ) → τ`` and
    ``forward_dynamics(q, q̇, τ, θ) → q̈`` in SX: the whole tree's at q_full = S q + o, projected
    on q (:class:`~symbolic.dynamics.models.lock_mimic.Coordinates`; without mimic joints, the
    tree's own). forward_dynamics is the articulated-body algorithm with τ less the damping
    torque, and None with mimic joints (a reduced system's, which it does not solve)."""
    coords, n_tree = tree.coordinates, len(tree.joints)

    def damping_of(th):
        return ca.vertcat(*(th[k] for k in tree.layout.damping))

    def dynamics(q, qdot, theta):
        inertias = body_inertias(tree, ca.vertsplit(theta))
        q_full, v_full = coords.lift(q), coords.lift(qdot, offset=False)
        M = spatial.crba(tree.joints, inertias, q_full)                # Featherstone 6.2
        bias = spatial.rnea(tree.joints, inertias, q_full, v_full, ca.SX.zeros(n_tree),
                            gravity)                                   # Featherstone 5.1
        return coords.project_matrix(M), coords.project(bias)

    def inverse_dynamics(q, qdot, qddot, theta):
        th = ca.vertsplit(theta)
        q_full, v_full = coords.lift(q), coords.lift(qdot, offset=False)
        tau = (spatial.rnea(tree.joints, body_inertias(tree, th), q_full, v_full,
                            coords.lift(qddot, offset=False), gravity) + damping_of(th) * v_full)
        return coords.project(tau)

    def forward_dynamics(q, qdot, tau, theta):
        th = ca.vertsplit(theta)
        return spatial.aba(tree.joints, body_inertias(tree, th), q, qdot,
                           tau - damping_of(th) * qdot, gravity)      # Featherstone 7.1

    return dynamics, inverse_dynamics, (forward_dynamics if coords.identity else None)


def build_robot_model(robot: RobotDescription, *, gravity=GRAVITY, name: str | None = None,
                      box_fraction: float = BOX_FRACTION,
                      lock: Mapping[str, float | None] | None = None,
                      fix_inertia: bool = False) -> RobotModel:
    """The :class:`RobotModel` of a robot description (docs/urdf.md).

    Parameters
    ----------
    robot : RobotDescription
        The links and joints as a reader gave them.
    gravity : 3 floats
        [m/s²] in the root frame (default 9.81 along −z).
    name : str, optional
        Model name (default: the description's).
    box_fraction : float
        θ's ± half-width as a fraction of each value.
    lock : mapping of joint name to position [rad or m] or None, optional
        Joints held fixed, as Pinocchio's ``buildReducedModel`` does (None: at the middle of
        the joint's range, 0 if it has none); the manifest records them.
    fix_inertia : bool
        Repair a non-physical inertia as MuJoCo's ``balanceinertia`` does (θ then holds the
        repaired numbers; the manifest, the file's) instead of refusing it.

    Raises
    ------
    RobotDescriptionError
        See :func:`build_tree`.
    """
    tree = build_tree(robot, lock=lock, fix_inertia=fix_inertia)
    layout, source = tree.layout, robot.source
    kinetic, potential, friction = energies(tree, gravity)
    dynamics, inverse_dynamics, forward_dynamics = _dynamics(tree, gravity)
    limits = [_limits(j) for j in tree.q_joints]
    file = Path(source.path).name
    return RobotModel(
        name=name or robot.name, n=tree.n, param_names=list(layout.names),
        param_nominal=layout.nominal, kinetic=kinetic, potential=potential, friction=friction,
        dynamics=dynamics, inverse_dynamics=inverse_dynamics, forward_dynamics=forward_dynamics,
        param_halfwidth=box_fraction * np.abs(layout.nominal),
        q_lower=[-np.pi if lo is None else lo for lo, _ in limits],
        q_upper=[np.pi if hi is None else hi for _, hi in limits],
        description=f"{source.format} robot {robot.name!r} ({file}, {tree.n} movable joints)",
        joint_labels=[j.name for j in tree.q_joints], manifest_extra=_manifest_extra(tree),
        link_pose=link_kinematics.link_pose(tree), link_names=link_kinematics.link_names(tree))


def _manifest_extra(tree: KinematicTree) -> dict:
    """The manifest's record of the robot: q's joint names, the file and its hash, effort
    limits, notes, and (only when there are some) the dry friction of q's joints (a mimic
    joint's own is not carried over), the mimic joints, the joints locked, the inertias
    repaired and the rotations snapped."""
    source = tree.description.source
    extra = {"joint_names": [j.name for j in tree.q_joints],
             source.format.lower(): {"file": Path(source.path).name, "sha256": source.sha256},
             "effort_limits": [None if j.effort is None or j.effort <= 0 else j.effort
                               for j in tree.q_joints],
             "notes": list(tree.notes)}
    optional = {"coulomb_friction": ([float(j.friction or 0.0) for j in tree.q_joints]
                                     if any(j.friction for j in tree.q_joints) else None),
                "mimic_joints": lock_mimic.mimic_record(tree.movable),
                "locked_joints": dict(tree.locked),
                "inertia_repairs": {r.link: r.record() for r in tree.repairs},
                "rotation_snaps": (tree.description.rotation_snaps
                                   if tree.description.rotation_snaps.get("angles") else None)}
    return extra | {key: value for key, value in optional.items() if value}


def _limits(joint: Joint) -> tuple[float | None, float | None]:
    """A movable joint's ``(lower, upper)``; a continuous joint has none."""
    if joint.kind is JointKind.CONTINUOUS:
        return None, None
    return joint.lower, joint.upper
