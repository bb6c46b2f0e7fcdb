"""A fixed-base robot from a URDF file: parsing, checks, θ, and its RobotModel (SPEC §10).

The standard library's XML parser reads links, joints (revolute, continuous, prismatic,
fixed), origins, axes, inertials, limits and ``<dynamics damping>``; meshes are never read.
Fixed joints merge their child links into the moving body above them. q is the movable
joints depth-first from the root (Pinocchio's order). θ holds each massive link's URDF
numbers — mass, centre of mass, inertia about it in the inertial frame's axes — and each
joint's damping, so changing them needs no regeneration. M(q) comes from CRBA, N(q, q̇) from
RNEA plus damping (:mod:`symbolic.spatial`); the energies T, V are written over a math
namespace so that sympy differentiates them independently (the twin, for n ≤ 3).
"""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from symbolic import spatial
from symbolic.lagrangian import ModelError, RobotModel

GRAVITY = (0.0, 0.0, -9.81)          # [m/s²] along −z of the root frame (SPEC §10)
#: Default ± box: this fraction of each θ value (SPEC §10).
BOX_FRACTION = 0.1
MOVABLE = ("revolute", "continuous", "prismatic")
KNOWN = (*MOVABLE, "fixed", "floating", "planar")
INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


class UrdfError(ModelError):
    """A URDF the toolchain cannot take (one line naming the element)."""


@dataclass
class Link:
    name: str
    mass: float = 0.0
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    com_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    inertia: np.ndarray = field(default_factory=lambda: np.zeros(6))   # ixx ixy ixz iyy iyz izz


@dataclass
class UrdfJoint:
    name: str
    kind: str
    parent: str
    child: str
    rotation: np.ndarray
    translation: np.ndarray
    axis: np.ndarray
    lower: float | None
    upper: float | None
    effort: float | None
    damping: float
    friction: float


@dataclass
class Robot:
    """The parsed tree: movable joints in q order, the links each moving body carries (with
    their fixed pose in the body frame) and the file's identity."""

    name: str
    joints: list            # spatial.Joint, q order
    urdf_joints: list       # UrdfJoint of each movable joint, q order
    bodies: list            # per movable joint: [(Link, R, p)] merged into its body
    sha256: str
    path: str
    notes: list = field(default_factory=list)


def rpy_matrix(rpy) -> np.ndarray:
    """URDF's fixed-axis roll–pitch–yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, s_p, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * s_p * sr - sy * cr, cy * s_p * cr + sy * sr],
                     [sy * cp, sy * s_p * sr + cy * cr, sy * s_p * cr - cy * sr],
                     [-s_p, cp * sr, cp * cr]])


def _floats(element, attr, default, count, where):
    text = element.get(attr) if element is not None else None
    if text is None:
        return np.array(default, float)
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        raise UrdfError(f"{where}: {attr}={text!r} is not {count} numbers") from None
    if values.size != count or not np.all(np.isfinite(values)):
        raise UrdfError(f"{where}: {attr}={text!r} is not {count} finite numbers")
    return values


def _scalar(element, attr, where, default=None):
    text = element.get(attr) if element is not None else None
    if text is None:
        return default
    try:
        value = float(text)
    except ValueError:
        raise UrdfError(f"{where}: {attr}={text!r} is not a number") from None
    if not np.isfinite(value):
        raise UrdfError(f"{where}: {attr}={text!r} is not finite")
    return value


def _origin(element, where):
    o = element.find("origin")
    return (rpy_matrix(_floats(o, "rpy", [0, 0, 0], 3, where)),
            _floats(o, "xyz", [0, 0, 0], 3, where))


def _parse_link(el) -> Link:
    name = el.get("name")
    where = f"link {name!r}"
    link = Link(name=name)
    inertial = el.find("inertial")
    if inertial is None:
        return link
    mass = _scalar(inertial.find("mass"), "value", f"{where} <mass>", 0.0)
    if mass < 0:
        raise UrdfError(f"{where}: negative mass {mass:g} kg")
    link.mass = mass
    link.com_rotation, link.com = _origin(inertial, f"{where} <inertial><origin>")
    inertia = inertial.find("inertia")
    link.inertia = np.array([_scalar(inertia, k, f"{where} <inertia>", 0.0)
                             for k in INERTIA_KEYS])
    xx, xy, xz, yy, yz, zz = link.inertia
    I = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    eig = np.linalg.eigvalsh(I)
    tol = 1e-12 * max(1.0, np.abs(eig).max())
    if eig[0] < -tol:
        raise UrdfError(f"{where}: inertia is not positive semi-definite (eigenvalues "
                        f"{np.array2string(eig, precision=3)})")
    if eig[2] > eig[0] + eig[1] + tol:
        raise UrdfError(f"{where}: inertia violates the triangle inequality (principal "
                        f"moments {np.array2string(eig, precision=3)})")
    return link


def _parse_joint(el) -> UrdfJoint:
    name, kind = el.get("name"), el.get("type")
    where = f"joint {name!r}"
    if kind not in KNOWN:
        raise UrdfError(f"{where}: unknown joint type {kind!r} (known: {', '.join(KNOWN)})")
    if kind in ("floating", "planar"):
        raise UrdfError(f"{where}: {kind} joints are not supported (fixed-base arms only)")
    if el.find("mimic") is not None:
        raise UrdfError(f"{where}: mimic joints are not supported")
    parent, child = el.find("parent"), el.find("child")
    if parent is None or child is None or not parent.get("link") or not child.get("link"):
        raise UrdfError(f"{where}: needs <parent link=...> and <child link=...>")
    R, p = _origin(el, f"{where} <origin>")
    axis = _floats(el.find("axis"), "xyz", [1, 0, 0], 3, f"{where} <axis>")
    if kind in MOVABLE:
        norm = np.linalg.norm(axis)
        if norm == 0:
            raise UrdfError(f"{where}: zero <axis>")
        axis = axis / norm
    limit, dyn = el.find("limit"), el.find("dynamics")
    lower, upper = (_scalar(limit, k, f"{where} <limit>") for k in ("lower", "upper"))
    if kind == "continuous" or (lower is not None and upper is not None and lower >= upper):
        lower = upper = None           # continuous, or a degenerate range: ±π (SPEC §10)
    return UrdfJoint(name=name, kind=kind, parent=parent.get("link"), child=child.get("link"),
                     rotation=R, translation=p, axis=axis, lower=lower, upper=upper,
                     effort=_scalar(limit, "effort", f"{where} <limit>"),
                     damping=_scalar(dyn, "damping", f"{where} <dynamics>", 0.0),
                     friction=_scalar(dyn, "friction", f"{where} <dynamics>", 0.0))


def _read_root(path: Path) -> ET.Element:
    if not path.is_file():
        raise UrdfError(f"URDF file {str(path)!r} does not exist")
    data = path.read_bytes()
    if not data.strip():
        raise UrdfError(f"URDF file {str(path)!r} is empty")
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise UrdfError(f"{path}: not XML ({exc})") from None
    if root.tag != "robot":
        raise UrdfError(f"{path}: the root element is <{root.tag}>, not <robot>")
    return root


def parse_urdf(path) -> Robot:
    """Read and check a URDF; raise :class:`UrdfError` with one line naming the element."""
    path = Path(path)
    root = _read_root(path)
    links = {}
    for el in root.findall("link"):
        if not el.get("name"):
            raise UrdfError(f"{path}: a <link> has no name")
        links[el.get("name")] = _parse_link(el)
    joints = [_parse_joint(el) for el in root.findall("joint")]
    parent_of: dict[str, UrdfJoint] = {}
    children: dict[str, list[UrdfJoint]] = {name: [] for name in links}
    for j in joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise UrdfError(f"joint {j.name!r}: link {end!r} is not defined")
        if j.child in parent_of:
            raise UrdfError(f"link {j.child!r} has two parents (joints "
                            f"{parent_of[j.child].name!r} and {j.name!r})")
        parent_of[j.child] = j
        children[j.parent].append(j)
    roots = [name for name in links if name not in parent_of]
    if len(roots) != 1:
        what = ("no root link (the joints form a loop)" if not roots
                else "several root links: " + ", ".join(roots))
        raise UrdfError(f"{path}: {what}")
    robot = Robot(name=root.get("name") or path.stem, joints=[], urdf_joints=[], bodies=[],
                  sha256=hashlib.sha256(path.read_bytes()).hexdigest(), path=str(path))
    seen = {roots[0]}
    # Depth-first from the root; a fixed child joins the body above it at a fixed pose.
    stack = [(j, -1, np.eye(3), np.zeros(3)) for j in reversed(children[roots[0]])]
    while stack:
        j, body, R_b, p_b = stack.pop()
        if j.child in seen:
            raise UrdfError(f"joint {j.name!r}: link {j.child!r} closes a loop")
        seen.add(j.child)
        R_j, p_j = R_b @ j.rotation, R_b @ j.translation + p_b    # in the body's frame
        if j.kind == "fixed":
            if body >= 0:
                robot.bodies[body].append((links[j.child], R_j, p_j))
            next_body, R_next, p_next = body, R_j, p_j
        else:
            robot.joints.append(spatial.Joint(
                name=j.name, parent=body, rotation=R_j, translation=p_j, axis=j.axis,
                kind="prismatic" if j.kind == "prismatic" else "revolute"))
            robot.urdf_joints.append(j)
            robot.bodies.append([(links[j.child], np.eye(3), np.zeros(3))])
            next_body, R_next, p_next = len(robot.joints) - 1, np.eye(3), np.zeros(3)
            if j.friction:
                robot.notes.append(f"joint {j.name!r}: Coulomb friction {j.friction:g} is "
                                   "ignored (only <dynamics damping> is modelled)")
        stack += [(c, next_body, R_next, p_next) for c in reversed(children[j.child])]
    if not robot.joints:
        raise UrdfError(f"{path}: no movable joint (revolute, continuous or prismatic)")
    _check_subtree_mass(robot)
    return robot


def _check_subtree_mass(robot: Robot) -> None:
    """A movable joint whose subtree has no mass and no inertia makes M singular."""
    heavy = [any(link.mass > 0 or np.any(link.inertia != 0) for link, _, _ in body)
             for body in robot.bodies]
    for i in reversed(range(len(robot.joints))):
        p = robot.joints[i].parent
        if p >= 0:
            heavy[p] = heavy[p] or heavy[i]
    for i, ok in enumerate(heavy):
        if not ok:
            raise UrdfError(f"joint {robot.joints[i].name!r}: the subtree it moves has no mass "
                            "or inertia (M would be singular)")


def theta_layout(robot: Robot):
    """θ names and nominal values: per massive link mass, com, inertia; per joint damping."""
    names, values = [], []
    for body in robot.bodies:
        for link, _, _ in body:
            if link.mass > 0 or np.any(link.inertia != 0):
                names += [f"{link.name}.mass", f"{link.name}.com_x", f"{link.name}.com_y",
                          f"{link.name}.com_z", *(f"{link.name}.{k}" for k in INERTIA_KEYS)]
                values += [link.mass, *link.com, *link.inertia]
    for j in robot.urdf_joints:
        names.append(f"{j.name}.damping")
        values.append(j.damping)
    return names, np.array(values, float)


def body_inertias(robot: Robot, theta: dict):
    """The spatial inertia of every moving body (SX, body frame) from θ by name: each merged
    link's (m, c, I_c) moved to the body frame and summed."""
    out = []
    for body in robot.bodies:
        total = ca.SX.zeros(6, 6)
        for link, R, p in body:
            key = f"{link.name}.mass"
            if key not in theta:
                continue
            m = theta[key]
            c = ca.vertcat(*(theta[f"{link.name}.com_{a}"] for a in "xyz"))
            xx, xy, xz, yy, yz, zz = (theta[f"{link.name}.{k}"] for k in INERTIA_KEYS)
            I = ca.vertcat(ca.horzcat(xx, xy, xz), ca.horzcat(xy, yy, yz),
                           ca.horzcat(xz, yz, zz))
            Rc = R @ link.com_rotation                    # inertial axes in the body frame
            total = total + spatial.spatial_inertia(m, R @ c + p, Rc @ I @ Rc.T)
        out.append(total)
    return out


def from_urdf(path, *, gravity=GRAVITY, name: str | None = None,
              box_fraction: float = BOX_FRACTION) -> RobotModel:
    """The :class:`RobotModel` of a URDF file (SPEC §10).

    Parameters
    ----------
    path : path
        The URDF file.
    gravity : 3 floats
        [m/s²] in the root frame (default 9.81 along −z).
    name : str, optional
        Model name (default: the URDF's robot name).
    box_fraction : float
        θ's ± half-width as a fraction of each value.
    """
    robot = parse_urdf(path)
    names, nominal = theta_layout(robot)
    from symbolic.models.urdf_energy import energies

    kinetic, potential, friction = energies(robot, names, gravity)

    def dynamics(q, qdot, theta):
        th = dict(zip(names, ca.vertsplit(theta)))
        inertias = body_inertias(robot, th)
        M = spatial.crba(robot.joints, inertias, q)                    # Featherstone 6.2
        bias = spatial.rnea(robot.joints, inertias, q, qdot, ca.SX.zeros(len(robot.joints)),
                            gravity)                                   # Featherstone 5.1
        return M, bias

    def inverse_dynamics(q, qdot, qddot, theta):
        th = dict(zip(names, ca.vertsplit(theta)))
        damping = ca.vertcat(*(th[f"{j.name}.damping"] for j in robot.joints))
        return (spatial.rnea(robot.joints, body_inertias(robot, th), q, qdot, qddot, gravity)
                + damping * qdot)

    limits = [(j.lower, j.upper) for j in robot.urdf_joints]
    efforts = [j.effort for j in robot.urdf_joints]
    return RobotModel(
        name=name or robot.name, n=len(robot.joints), param_names=names,
        param_nominal=nominal, kinetic=kinetic, potential=potential, friction=friction,
        dynamics=dynamics, inverse_dynamics=inverse_dynamics,
        param_halfwidth=box_fraction * np.abs(nominal),
        q_lower=[-np.pi if lo is None else lo for lo, _ in limits],
        q_upper=[np.pi if hi is None else hi for _, hi in limits],
        description=f"URDF robot {robot.name!r} ({Path(path).name}, {len(robot.joints)} "
                    "movable joints)",
        joint_labels=[j.name for j in robot.joints],
        manifest_extra={"joint_names": [j.name for j in robot.joints],
                        "urdf": {"file": Path(path).name, "sha256": robot.sha256},
                        "effort_limits": [None if e is None or e <= 0 else e for e in efforts],
                        "notes": robot.notes})
