"""The identified URDF: the input file with only its ``<inertial>`` and ``<dynamics>`` changed.

A body's identified π (:mod:`itogen.symbolic.dynamics.regressor`'s order, body frame) goes to
the body's own link, the joint's child, whose frame is the body frame. Where fixed joints merged
other massive links into the body (a hand on a wrist), those keep the file's values and the
body's link takes the rest, π − Σ π_merged, when that rest is itself a real body; otherwise
the whole π goes to the body's link, the merged links lose their ``<inertial>``, and a note
says so (for the file's leading comment). What a URDF cannot hold (a friction offset, the
tanh width) the caller names in that comment and carries in its JSON.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence

import numpy as np

from itogen.symbolic.dynamics.models.kinematic_tree import KinematicTree
from itogen.symbolic.dynamics.regressor import standard_parameters_function
from itogen.symbolic.identification.consistency import log_cholesky_of, urdf_inertial_of


def link_parameters(tree: KinematicTree) -> dict[str, np.ndarray]:
    """π of each massive link alone, in its body's frame, from the file's θ (the same body
    inertias as M and N, with every other link's slots at zero)."""
    pi_of = standard_parameters_function(tree)
    out = {}
    for b, placed, slots in tree.massive_links():
        theta = np.zeros(len(tree.layout.names))
        idx = [slots.mass, *slots.com, *slots.inertia]
        theta[idx] = tree.layout.nominal[idx]
        out[placed.link.name] = np.array(pi_of(theta)).ravel()[10 * b:10 * b + 10]
    return out


def _consistent(pi) -> bool:
    try:
        log_cholesky_of(pi)
    except ValueError:
        return False
    return True


def body_inertials(tree: KinematicTree, pi: Sequence[float]):
    """Per link, its new ``(mass, com, inertia about the com)`` in its own frame, or None to
    drop its ``<inertial>`` (a body of π = 0 and no merged mass stays massless); and the notes
    on bodies whose merged links were folded in.

    Raises
    ------
    ValueError
        ``pi`` that is not ten numbers a body, or a body's π that is not a real body.
    """
    pi = np.asarray(pi, float)
    if pi.shape != (10 * len(tree.bodies),):
        raise ValueError(f"pi must hold 10 values a body ({10 * len(tree.bodies)}), "
                         f"got {pi.shape}")
    merged, out, notes = link_parameters(tree), {}, []
    for b, body in enumerate(tree.bodies):
        own, body_pi = body[0].link.name, pi[10 * b:10 * b + 10]
        others = [p.link.name for p in body[1:] if p.link.name in merged]
        if not np.any(body_pi) and not others:     # a massless body stays massless
            out[own] = None
            continue
        if not _consistent(body_pi):
            raise ValueError(f"the body of link {own!r} is not a real body (its pseudo-inertia "
                             "is not positive definite)")
        rest = body_pi - sum((merged[name] for name in others), np.zeros(10))
        if not _consistent(rest):
            rest = body_pi
            out.update({name: None for name in others})
            notes.append(f"{', '.join(others)}: folded into {own} (the rest of the body "
                         "was not a real body alone)")
        out[own] = urdf_inertial_of(rest)
    return out, notes


def _number(value: float) -> str:
    return repr(float(value))


def identified_urdf(path, inertials: Mapping[str, tuple | None],
                    friction: Mapping[str, tuple[float, float]], comment: str) -> str:
    """The text of ``path`` with the links' ``<inertial>`` of ``inertials`` (``(m, c, I_c)``;
    None drops it) and the joints' ``<dynamics damping= friction=>`` of ``friction``
    (``(f_v, f_c)``), and ``comment`` first. Numbers are written to round-trip exactly.

    Raises
    ------
    ValueError
        A link or joint name that the file does not have, named.
    """
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    root = ET.parse(path, parser).getroot()
    links = {el.get("name"): el for el in root.iter("link")}
    joints = {el.get("name"): el for el in root.iter("joint")}
    unknown = sorted(set(inertials) - set(links)) + sorted(set(friction) - set(joints))
    if unknown:
        raise ValueError(f"{path}: no link or joint named {', '.join(map(repr, unknown))}")
    for name, value in inertials.items():
        link = links[name]
        for old in link.findall("inertial"):
            link.remove(old)
        if value is not None:
            link.insert(0, _inertial_element(*value))
    for name, (f_v, f_c) in friction.items():
        joint = joints[name]
        dynamics = joint.find("dynamics")
        if dynamics is None:
            dynamics = ET.SubElement(joint, "dynamics")
        dynamics.set("damping", _number(f_v))
        dynamics.set("friction", _number(f_c))
    root.insert(0, ET.Comment(f" {comment} "))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def _inertial_element(mass, com, inertia) -> ET.Element:
    el = ET.Element("inertial")
    ET.SubElement(el, "origin", xyz=" ".join(map(_number, com)), rpy="0 0 0")
    ET.SubElement(el, "mass", value=_number(mass))
    I = np.asarray(inertia, float)
    ET.SubElement(el, "inertia", ixx=_number(I[0, 0]), ixy=_number(I[0, 1]),
                  ixz=_number(I[0, 2]), iyy=_number(I[1, 1]), iyz=_number(I[1, 2]),
                  izz=_number(I[2, 2]))
    return el
