"""The identified URDF (symbolic/identification/urdf_out.py): new inertial and friction values
read back exactly, by itogen and by Pinocchio, and nothing else in the file changed."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from itogen.runtime.model.checks_urdf import pinocchio_model
from itogen.symbolic.dynamics.models.kinematic_tree import build_tree
from itogen.symbolic.dynamics.models.urdf import read_urdf
from itogen.symbolic.dynamics.regressor import standard_parameters_function
from itogen.symbolic.identification.consistency import (
    log_cholesky_of,
)
from itogen.symbolic.identification.urdf_out import (
    body_inertials,
    identified_urdf,
    link_parameters,
)
from tests.helpers import pi_of_theta, robot_urdf

pin = pytest.importorskip("pinocchio")



def _pi(tree):
    return np.array(standard_parameters_function(tree)(tree.layout.nominal)).ravel()


def _perturbed(pi, seed):
    """Each body moved by N(0, 0.1) in its log-Cholesky coordinates: still a real body."""
    rng, out = np.random.default_rng(seed), pi.copy().reshape(-1, 10)
    for k, body in enumerate(out):
        theta = log_cholesky_of(body) + rng.normal(0, 0.1, 10)
        out[k] = pi_of_theta(theta)
    return out.ravel()


def _without(path_or_text, tags=("inertial", "dynamics")):
    """The file's elements and attributes but ``tags`` and comments, canonical."""
    if str(path_or_text).lstrip().startswith("<"):
        root = ET.fromstring(path_or_text)
    else:
        root = ET.parse(path_or_text).getroot()
    for parent in root.iter():
        for child in [c for c in parent if c.tag in tags]:
            parent.remove(child)
    return ET.canonicalize(ET.tostring(root), strip_text=True)


@pytest.mark.parametrize("name", ["double_pendulum", "ur5_robot", "xarm7"])
def test_the_identified_values_read_back_and_nothing_else_changes(name, tmp_path):
    path = robot_urdf(name)
    tree = build_tree(read_urdf(path))
    pi = _perturbed(_pi(tree), seed=1)
    text, notes = _write_and_check(path, tree, pi, tmp_path)
    assert _without(text) == _without(path)
    assert "identified by a test" in text
    assert not notes


def _write_and_check(path, tree, pi, tmp_path):
    """Write π and a friction per joint, read the file back with itogen and Pinocchio, and
    compare; the text and the notes."""
    inertials, notes = body_inertials(tree, pi)
    friction = {j.name: (0.1 + k, 0.01 * k) for k, j in enumerate(tree.q_joints)}
    text = identified_urdf(path, inertials, friction, "identified by a test")
    out = tmp_path / "identified.urdf"
    out.write_text(text)
    back = build_tree(read_urdf(out))
    np.testing.assert_allclose(_pi(back), pi, rtol=0, atol=1e-12 * np.max(np.abs(pi)))
    assert [(j.damping, j.friction) for j in back.q_joints] == list(friction.values())
    pm = pinocchio_model(str(out))
    theirs = np.concatenate([pm.inertias[i].toDynamicParameters() for i in range(1, pm.njoints)])
    np.testing.assert_allclose(theirs, pi, rtol=0, atol=1e-12 * np.max(np.abs(pi)))
    return text, notes


def test_a_merged_link_keeps_its_values_when_the_rest_is_a_real_body(tmp_path):
    """The Panda's hand is fixed to link 7. Link 7 alone ×1.1: the hand keeps the file's
    inertial and link 7 takes the rest. The hand's own π with 0.2 % less mass: the rest is no
    body, so the hand is folded into link 7 and the file says so. Both read back exactly."""
    path = robot_urdf("panda")
    tree = build_tree(read_urdf(path))
    links, pi = link_parameters(tree), _pi(tree).reshape(-1, 10)
    b = next(k for k, body in enumerate(tree.bodies) if body[0].link.name == "panda_link7")
    pi[b] = 1.1 * links["panda_link7"] + links["panda_hand"]
    text, notes = _write_and_check(path, tree, pi.ravel(), tmp_path)
    assert not notes and _without(text, ("inertial", "dynamics")) == _without(path)
    assert ET.fromstring(text).find("link[@name='panda_hand']/inertial") is not None

    theta = log_cholesky_of(links["panda_hand"])
    theta[0] -= 0.001
    pi[b] = pi_of_theta(theta)
    text, notes = _write_and_check(path, tree, pi.ravel(), tmp_path)
    assert notes == ["panda_hand: folded into panda_link7 (the rest of the body was not a "
                     "real body alone)"]
    assert ET.fromstring(text).find("link[@name='panda_hand']/inertial") is None


def test_unknown_names_and_unreal_bodies_are_refused():
    path = robot_urdf("double_pendulum")
    tree = build_tree(read_urdf(path))
    with pytest.raises(ValueError, match="'no_such_link'"):
        identified_urdf(path, {"no_such_link": None}, {}, "x")
    bad = _pi(tree)
    bad[9] = 10.0                                   # I_zz far beyond I_xx + I_yy
    with pytest.raises(ValueError, match="not a real body"):
        body_inertials(tree, bad)
    with pytest.raises(ValueError, match="10 values a body"):
        body_inertials(tree, bad[:5])
