"""A fixed-base robot from a URDF file: its XML read into a robot description, then built.

The standard library's XML parser reads links, joints (revolute, continuous, prismatic,
fixed), origins, axes, inertials, limits, ``<dynamics damping>`` and ``<mimic>``; meshes are
never read.
What only the file can get wrong is checked here: numbers, joint types, mimic tags and
masses. The inertias' physics, the tree (fixed links merged, q in Pinocchio's order), θ and
the RobotModel come from :mod:`symbolic.dynamics.models.kinematic_tree`, which a reader of another
format can feed the same way (README, "Your robot from a URDF").
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from itogen.symbolic.dynamics.lagrangian import RobotModel
from itogen.symbolic.dynamics.models.kinematic_tree import (
    BOX_FRACTION,
    GRAVITY,
    build_robot_model,
    build_tree,
)
from itogen.symbolic.dynamics.models.robot_description import (
    INERTIA_KEYS,
    Inertial,
    Joint,
    JointKind,
    Link,
    Mimic,
    RobotDescription,
    RobotDescriptionError,
    Source,
)

#: The ``type`` values URDF defines; floating and planar are refused (fixed-base arms only).
KNOWN = (*(kind.value for kind in JointKind), "floating", "planar")


class UrdfError(RobotDescriptionError):
    """A URDF the toolchain cannot take (one line naming the element)."""


#: rpy angles within this of a multiple of π/6 [rad] are taken as that multiple, their cosine
#: and sine exact (0, ±½, ±1; ±√3/2 rounded once): a file's π/2 written as 1.5707963267948966
#: then gives rotation entries of exactly 0 and ±1, which the generated code multiplies by
#: nothing (docs/urdf.md, "Rotations snapped").
ROTATION_SNAP = 1e-9
#: cos and sin of k·π/6, k = 0…11.
_HALF, _ROOT = 0.5, float(np.sqrt(3.0) / 2)
_EXACT = ((1.0, 0.0), (_ROOT, _HALF), (_HALF, _ROOT), (0.0, 1.0), (-_HALF, _ROOT),
          (-_ROOT, _HALF), (-1.0, 0.0), (-_ROOT, -_HALF), (-_HALF, -_ROOT), (0.0, -1.0),
          (_HALF, -_ROOT), (_ROOT, -_HALF))


def snapped_angle(angle: float, tolerance: float = ROTATION_SNAP) -> int | None:
    """k where ``angle`` is within ``tolerance`` of k·π/6, else None."""
    k = round(angle / (np.pi / 6))
    return k if abs(angle - k * np.pi / 6) <= tolerance else None


def _cos_sin(angle: float, tolerance: float | None) -> tuple[float, float]:
    k = None if tolerance is None else snapped_angle(angle, tolerance)
    return (np.cos(angle), np.sin(angle)) if k is None else _EXACT[k % 12]


def rpy_matrix(rpy, tolerance: float | None = ROTATION_SNAP) -> np.ndarray:
    """URDF's fixed-axis roll–pitch–yaw: R = Rz(yaw) Ry(pitch) Rx(roll), each angle within
    ``tolerance`` of a multiple of π/6 taken as it (:data:`ROTATION_SNAP`; None: the angles'
    cos and sin as they are)."""
    (cr, sr), (cp, s_p), (cy, sy) = (_cos_sin(a, tolerance) for a in rpy)
    return np.array([[cy * cp, cy * s_p * sr - sy * cr, cy * s_p * cr + sy * sr],
                     [sy * cp, sy * s_p * sr + cy * cr, sy * s_p * cr - cy * sr],
                     [-s_p, cp * sr, cp * cr]])


def rotation_snaps(root: ET.Element) -> dict:
    """What snapping changed in a URDF's rotations: ``angles``, how many of its rpy angles
    were taken as a multiple of π/6 (0 excluded), and ``largest_change``, the largest
    difference of a rotation entry from the file's angles computed as they are."""
    angles, largest = 0, 0.0
    for origin in root.iter("origin"):
        text = origin.get("rpy")
        try:
            rpy = [float(v) for v in text.split()] if text else []
        except ValueError:
            continue                             # refused where the origin is read
        if len(rpy) != 3 or not np.all(np.isfinite(rpy)):
            continue
        angles += sum(a != 0 and snapped_angle(a) is not None for a in rpy)
        largest = max(largest, float(np.abs(rpy_matrix(rpy) - rpy_matrix(rpy, None)).max()))
    return {"angles": angles, "largest_change": largest}


def snapped_urdf_text(text: str) -> str:
    """The URDF ``text`` with each rpy angle that snapping takes as k·π/6 written as the
    double nearest k·π/6: the file another reader (Pinocchio) turns into the rotations this
    one builds, to rounding (≈ 1e-16)."""
    def one(match):
        values = match.group(2).split()
        try:
            angles = [float(v) for v in values]
        except ValueError:
            return match.group(0)
        out = [repr(k * np.pi / 6) if (k := snapped_angle(a)) is not None else v
               for a, v in zip(angles, values)]
        return f'{match.group(1)}{" ".join(out)}{match.group(3)}'

    return re.sub(r'(\brpy\s*=\s*")([^"]*)(")', one, text)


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
    inertial = el.find("inertial")
    if inertial is None:
        return Link(name=name)
    mass = _scalar(inertial.find("mass"), "value", f"{where} <mass>", 0.0)
    if mass < 0:
        raise UrdfError(f"{where}: negative mass {mass:g} kg")
    rotation, com = _origin(inertial, f"{where} <inertial><origin>")
    inertia = inertial.find("inertia")
    values = Inertial(mass=mass, com=com, rotation=rotation,
                      inertia=[_scalar(inertia, k, f"{where} <inertia>", 0.0)
                               for k in INERTIA_KEYS])
    return Link(name=name, inertial=values)


def _joint_kind(el, where: str) -> JointKind:
    """The joint's kind; unknown, floating and planar joints are refused."""
    kind = el.get("type")
    if kind not in KNOWN:
        raise UrdfError(f"{where}: unknown joint type {kind!r} (known: {', '.join(KNOWN)})")
    if kind in ("floating", "planar"):
        raise UrdfError(f"{where}: {kind} joints are not supported (fixed-base arms only)")
    return JointKind(kind)


def _mimic(el, where: str) -> Mimic | None:
    """``<mimic joint= multiplier= offset=>`` (multiplier 1 and offset 0 by default)."""
    mimic = el.find("mimic")
    if mimic is None:
        return None
    if not mimic.get("joint"):
        raise UrdfError(f"{where}: <mimic> needs joint=...")
    return Mimic(joint=mimic.get("joint"),
                 multiplier=_scalar(mimic, "multiplier", f"{where} <mimic>", 1.0),
                 offset=_scalar(mimic, "offset", f"{where} <mimic>", 0.0))


def _parse_joint(el) -> Joint:
    name = el.get("name")
    where = f"joint {name!r}"
    kind = _joint_kind(el, where)
    parent, child = el.find("parent"), el.find("child")
    if parent is None or child is None or not parent.get("link") or not child.get("link"):
        raise UrdfError(f"{where}: needs <parent link=...> and <child link=...>")
    R, p = _origin(el, f"{where} <origin>")
    axis = _floats(el.find("axis"), "xyz", [1, 0, 0], 3, f"{where} <axis>")
    if kind.movable:
        norm = np.linalg.norm(axis)
        if norm == 0:
            raise UrdfError(f"{where}: zero <axis>")
        axis = axis / norm
    limit, dyn = el.find("limit"), el.find("dynamics")
    lower, upper = (_scalar(limit, k, f"{where} <limit>") for k in ("lower", "upper"))
    if lower is not None and upper is not None and lower >= upper:
        lower = upper = None           # a degenerate range (URDF writes 0 0): no limits, ±π
    return Joint(name=name, kind=kind, parent=parent.get("link"), child=child.get("link"),
                 rotation=R, translation=p, axis=axis, lower=lower, upper=upper,
                 effort=_scalar(limit, "effort", f"{where} <limit>"),
                 velocity=_scalar(limit, "velocity", f"{where} <limit>"),
                 damping=_scalar(dyn, "damping", f"{where} <dynamics>", 0.0),
                 friction=_scalar(dyn, "friction", f"{where} <dynamics>", 0.0),
                 mimic=_mimic(el, where))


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


def read_urdf(path) -> RobotDescription:
    """Read a URDF into a robot description; raise :class:`UrdfError` with one line naming
    the element. The tree itself is checked by
    :func:`~symbolic.dynamics.models.kinematic_tree.build_tree`."""
    path = Path(path)
    root = _read_root(path)
    links = []
    for el in root.findall("link"):
        if not el.get("name"):
            raise UrdfError(f"{path}: a <link> has no name")
        links.append(_parse_link(el))
    joints = tuple(_parse_joint(el) for el in root.findall("joint"))
    source = Source(format="URDF", path=str(path),
                    sha256=hashlib.sha256(path.read_bytes()).hexdigest())
    return RobotDescription(name=root.get("name") or path.stem, links=tuple(links),
                            joints=joints, source=source, rotation_snaps=rotation_snaps(root))


def from_urdf(path, *, gravity=GRAVITY, name: str | None = None,
              box_fraction: float = BOX_FRACTION, lock: Mapping[str, float | None] | None = None,
              fix_inertia: bool = False) -> RobotModel:
    """The :class:`RobotModel` of a URDF file (README, "Your robot from a URDF").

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
    lock : mapping of joint name to position [rad or m] or None, optional
        Joints held fixed, as Pinocchio's ``buildReducedModel`` does; None: at the middle of
        the joint's limits (0 if it has none). The joints that mimic one follow it.
    fix_inertia : bool
        Repair an inertia that is not positive semi-definite or breaks the triangle
        inequality as MuJoCo's ``balanceinertia`` does (:mod:`symbolic.dynamics.models.inertia`),
        instead of refusing the file; the manifest records each repair.

    Raises
    ------
    UrdfError
        A file the toolchain cannot take, in one line naming the element.
    """
    robot = read_urdf(path)
    try:
        model = build_robot_model(robot, gravity=gravity, name=name, box_fraction=box_fraction,
                                  lock=lock, fix_inertia=fix_inertia)
    except RobotDescriptionError as exc:        # the tree's refusals, as a URDF's
        if exc.template is not None:
            raise UrdfError.naming(exc.template) from None
        raise UrdfError(str(exc)) from None
    regressor = functools.partial(_full_regressor, robot, gravity, lock, fix_inertia)
    return dataclasses.replace(model, regressor=regressor)


def _full_regressor(robot, gravity, lock, fix_inertia):
    """The URDF's full joint-torque regressor (the model's ``regressor``), built when the
    identification group is generated."""
    from itogen.symbolic.dynamics.regressor import full_regressor_function

    return full_regressor_function(build_tree(robot, lock=lock, fix_inertia=fix_inertia),
                                   gravity)
