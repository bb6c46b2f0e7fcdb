"""Mimic joints: no coordinate of their own; M and N those of the reduced system, against
Pinocchio's ``buildModelFromUrdf(path, mimic=True)`` and the sympy twin.

Pinocchio drops a mimic joint's damping; here it maps through S (Sᵀ D S q̇), so the reference
damping is taken from Pinocchio's model without mimic joints."""

from __future__ import annotations

import numpy as np
import pytest

from itogen.runtime.model.checks_urdf import pinocchio_model
from itogen.symbolic.dynamics.models import UrdfError, from_urdf
from itogen.symbolic.dynamics.models.kinematic_tree import build_tree
from itogen.symbolic.dynamics.models.urdf import read_urdf
from tests.helpers import robot_urdf, workspace
from tests.symbolic.pinocchio_oracle import rel, states, worst_errors

pin = pytest.importorskip("pinocchio")

RTOL = 1e-12


def _selection(path) -> np.ndarray:
    return build_tree(read_urdf(path)).coordinates.selection()


@pytest.mark.parametrize(("name", "q_names"), [
    ("panda", [*(f"panda_joint{k}" for k in range(1, 8)), "panda_finger_joint1"]),
    ("mimic_chain", ["j1", "j3"]),
])
def test_reduced_dynamics_equal_pinocchio_with_mimic_joints(name, q_names):
    path = str(robot_urdf(name))
    model = from_urdf(path)
    pm, full = pinocchio_model(path, mimic=True), pinocchio_model(path)
    assert model.manifest_extra["joint_names"] == q_names and model.n == pm.nv == len(q_names)
    S = _selection(path)
    D = S.T @ np.diag(full.damping) @ S
    worst = worst_errors(model, pm, damping=lambda v: D @ v, count=100)
    assert max(worst.values()) <= RTOL, worst


def test_multiplier_and_offset_reach_the_tree():
    """q_j2 = −1.5 q_j1 + 0.3 and q_j4 = 2 q_j3 − 0.1: the tree's M at those coordinates,
    projected by S, is the model's M (Pinocchio without mimic joints as the tree)."""
    path = str(robot_urdf("mimic_chain"))
    model, full = from_urdf(path), pinocchio_model(path)
    S, offset = _selection(path), np.array([0.0, 0.3, 0.0, -0.1])
    assert np.array_equal(S, [[1, 0], [-1.5, 0], [0, 1], [0, 2]])
    data = full.createData()
    for q, v, _ in states(model, np.random.default_rng(3), 10):
        q_full = S @ q + offset
        M_ref = pin.crba(full, full.createData(), q_full)
        M_ref = S.T @ (np.triu(M_ref) + np.triu(M_ref, 1).T) @ S
        N_ref = S.T @ (pin.nonLinearEffects(full, data, q_full, S @ v)
                       + full.damping * (S @ v))
        theta = model.param_nominal
        assert rel(np.array(workspace(model).function("M")(q, theta)), M_ref) <= RTOL
        assert rel(np.array(workspace(model).function("N")(q, v, theta)).ravel(),
                   N_ref) <= RTOL


def test_sympy_twin_of_the_reduced_system(tmp_path):
    """One joint and a prismatic mimic of it (multiplier −0.2, offset 0.05): the sympy
    Lagrangian of T(S q + o, S q̇), V(S q + o) equals the projected CRBA/RNEA."""
    path = tmp_path / "r.urdf"
    path.write_text(_robot(_LINK.format(n="a"), _LINK.format(n="b"), _joint("j1", "base", "a"),
                           _joint("j2", "a", "b", '<mimic joint="j1" multiplier="-0.2" '
                                  'offset="0.05"/><dynamics damping="0.3"/>',
                                  kind="prismatic")))
    model = from_urdf(path)
    M_sym, N_sym = model.sympy_functions()
    theta = model.param_nominal
    for q, v, _ in states(model, np.random.default_rng(2), 10):
        M = np.array(workspace(model).function("M")(q, theta))
        N = np.array(workspace(model).function("N")(q, v, theta)).ravel()
        assert rel(np.array(M_sym(q, theta), float), M) <= RTOL
        assert rel(np.array(N_sym(q, v, theta), float).ravel(), N) <= RTOL


def test_manifest_records_the_mimic_joints_and_theta_keeps_every_link():
    model = from_urdf(robot_urdf("mimic_chain"))
    assert model.manifest_extra["mimic_joints"] == {
        "j2": {"joint": "j1", "multiplier": -1.5, "offset": 0.3},
        "j4": {"joint": "j3", "multiplier": 2.0, "offset": -0.1}}
    names = list(model.param_names)
    assert [n for n in names if n.endswith(".mass")] == ["a.mass", "b.mass", "c.mass", "d.mass"]
    assert names[-4:] == ["j1.damping", "j2.damping", "j3.damping", "j4.damping"]
    assert list(model.q_lower) == [-1, -2] and "mimic_joints" not in from_urdf(
        robot_urdf("panda_arm")).manifest_extra


def test_a_massless_mimic_subtree_is_accepted(tmp_path):
    """q does not move a mimic joint alone, so a massless body behind it leaves M regular."""
    path = tmp_path / "r.urdf"
    path.write_text(_robot(_LINK.format(n="a"), '<link name="tip"/>',
                           _joint("j1", "base", "a"),
                           _joint("j2", "a", "tip", '<mimic joint="j1" multiplier="2"/>')))
    model = from_urdf(path)
    assert model.n == 1 and np.array(workspace(model).function("M")([0.2],
                                                                    model.param_nominal)) > 0


_LINK = ('<link name="{n}"><inertial><mass value="1"/><origin xyz="0 0 0.1"/>'
         '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>')


def _joint(name, parent, child, extra="", kind="revolute"):
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child '
            f'link="{child}"/><axis xyz="0 1 0"/>{extra}</joint>')


def _robot(*parts):
    return '<robot name="r"><link name="base"/>' + "".join(parts) + "</robot>"


THREE = (_LINK.format(n="a"), _LINK.format(n="b"), _LINK.format(n="c"))
BAD = {
    "no joint=": (_joint("j2", "a", "b", "<mimic/>"), "joint 'j2': <mimic> needs joint="),
    "missing": (_joint("j2", "a", "b", '<mimic joint="nope"/>'),
                "joint 'j2': mimics 'nope', not a joint"),
    "itself": (_joint("j2", "a", "b", '<mimic joint="j2"/>'), "joint 'j2': mimics itself"),
    "of a fixed joint": (_joint("j2", "a", "b", kind="fixed")
                         + _joint("j3", "b", "c", '<mimic joint="j2"/>'),
                         "joint 'j3': mimics 'j2', a fixed joint"),
    "of a mimic": (_joint("j2", "a", "b", '<mimic joint="j1"/>')
                   + _joint("j3", "b", "c", '<mimic joint="j2"/>'),
                   "joint 'j3': mimics 'j2', itself a mimic joint"),
    "bad multiplier": (_joint("j2", "a", "b", '<mimic joint="j1" multiplier="x"/>'),
                       "joint 'j2' <mimic>: multiplier='x' is not a number"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_mimic_is_refused_in_one_line(tmp_path, case):
    joints, expected = BAD[case]
    path = tmp_path / "r.urdf"
    path.write_text(_robot(*THREE, _joint("j1", "base", "a"), joints))
    with pytest.raises(UrdfError) as info:
        from_urdf(path)
    assert expected in str(info.value) and "\n" not in str(info.value), str(info.value)


def test_a_fixed_joints_mimic_is_ignored_with_a_note(tmp_path):
    """TALOS's gripper has fixed joints carrying <mimic>: Pinocchio and urdfdom ignore the tag,
    so itogen does too, and says so; the robot equals Pinocchio's."""
    pin = pytest.importorskip("pinocchio")
    path = tmp_path / "r.urdf"
    limit = '<limit lower="-3" upper="3" effort="10" velocity="1"/>'
    path.write_text(_robot(*THREE, _joint("j1", "base", "a", limit),
                           _joint("j2", "a", "b", '<mimic joint="j1"/>', kind="fixed"),
                           _joint("j3", "b", "c", limit)))
    model = from_urdf(path)
    assert list(model.manifest_extra["joint_names"]) == ["j1", "j3"]
    assert "joint 'j2': a fixed joint; its <mimic> of 'j1' is ignored" in (
        model.manifest_extra["notes"])
    pm = pinocchio_model(str(path), mimic=True)
    assert pm.nv == 2
    data, q = pm.createData(), np.array([0.3, -0.7])
    M = pin.crba(pm, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    np.testing.assert_allclose(np.array(workspace(model).function("M")(q, model.param_nominal)),
                               M, rtol=1e-12, atol=0)
