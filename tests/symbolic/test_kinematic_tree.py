"""The format-neutral robot builder: descriptions written in Python, no XML.

A two-joint arm whose first body carries a fixed child link: q's order, the merged body, θ's
layout and M(q) against its closed form; then the trees the builder refuses.
"""

from __future__ import annotations

import enum

import numpy as np
import pytest

from itogen.symbolic.dynamics import spatial
from itogen.symbolic.dynamics.models.kinematic_tree import build_robot_model, build_tree
from itogen.symbolic.dynamics.models.robot_description import (
    Inertial,
    Joint,
    JointKind,
    Link,
    Mimic,
    RobotDescription,
    RobotDescriptionError,
    Source,
)
from tests.helpers import workspace

SOURCE = Source(format="Python", path="toy.py", sha256="0" * 64)
RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])     # 90° about z


def _link(name, mass, com=(0, 0, 0), inertia=(0.01, 0, 0, 0.01, 0, 0.01)):
    return Link(name, Inertial(mass=mass, com=com, inertia=inertia))


def _arm(*, joints=None) -> RobotDescription:
    """base –j1 (revolute z)→ a –fixed (0.5 m along x, 90° about z)→ a_tip –j2 (prismatic
    along a_tip's x, 0.2 m further)→ b. The joints are listed child first, so q's order must
    come from the tree, not from the list."""
    links = (Link("base", Inertial(mass=3.0, inertia=(1, 0, 0, 1, 0, 1))),
             _link("a", 1.0, com=(0.1, 0, 0)),
             _link("a_tip", 2.0, inertia=(0.02, 0, 0, 0.03, 0, 0.04)),
             _link("b", 0.5, inertia=(0.005, 0, 0, 0.005, 0, 0.005)))
    default = (Joint("j2", JointKind.PRISMATIC, "a_tip", "b", translation=(0.2, 0, 0),
                     lower=-0.1, upper=0.3, damping=0.7),
               Joint("tip", JointKind.FIXED, "a", "a_tip", rotation=RZ90,
                     translation=(0.5, 0, 0)),
               Joint("j1", JointKind.REVOLUTE, "base", "a", axis=(0, 0, 1), damping=0.2,
                     effort=5.0))
    return RobotDescription(name="toy", links=links,
                            joints=default if joints is None else joints, source=SOURCE)


def test_joint_kind_is_an_enum_and_spatial_joints_use_it():
    assert issubclass(JointKind, enum.Enum)
    assert [k.value for k in JointKind] == ["revolute", "continuous", "prismatic", "fixed"]
    tree = build_tree(_arm())
    assert [j.kind for j in tree.joints] == [JointKind.REVOLUTE, JointKind.PRISMATIC]
    with pytest.raises(ValueError, match="fixed joint"):
        spatial.Joint("f", -1, np.eye(3), np.zeros(3), np.array([1.0, 0, 0]), JointKind.FIXED)


def test_q_order_and_the_merged_body():
    tree = build_tree(_arm())
    assert [j.name for j in tree.joints] == ["j1", "j2"]
    assert [j.parent for j in tree.joints] == [-1, 0]
    assert [[placed.link.name for placed in body] for body in tree.bodies] == [["a", "a_tip"],
                                                                             ["b"]]
    tip = tree.bodies[0][1]
    assert np.array_equal(tip.rotation, RZ90) and np.allclose(tip.translation, [0.5, 0, 0])
    # j2's frame is given in a_tip's frame; in the body of j1 it is turned by 90° about z.
    assert np.allclose(tree.joints[1].translation, [0.5, 0.2, 0])
    assert np.array_equal(tree.joints[1].rotation, RZ90)


def test_q_order_is_depth_first():
    links = tuple(_link(n, 1.0) for n in ("base", "a", "a2", "b"))
    joints = (Joint("jb", JointKind.REVOLUTE, "base", "b"),
              Joint("ja2", JointKind.CONTINUOUS, "a", "a2"),
              Joint("ja", JointKind.REVOLUTE, "base", "a"))
    robot = RobotDescription(name="fork", links=links, joints=joints, source=SOURCE)
    # base's children by joint name (ja, jb), not in the list's order, as Pinocchio takes
    # them; each subtree before the next sibling.
    assert [j.name for j in build_tree(robot).joints] == ["ja", "ja2", "jb"]


def test_theta_layout_is_spelled_once_and_indexes_the_names():
    layout = build_tree(_arm()).layout
    fields = ["mass", "com_x", "com_y", "com_z", "ixx", "ixy", "ixz", "iyy", "iyz", "izz"]
    assert list(layout.names) == ([f"{link}.{f}" for link in ("a", "a_tip", "b")
                                   for f in fields] + ["j1.damping", "j2.damping"])
    assert list(layout.inertials) == ["a", "a_tip", "b"]     # the fixed root's base is not in θ
    tip = layout.inertials["a_tip"]
    assert layout.names[tip.mass] == "a_tip.mass" and layout.nominal[tip.mass] == 2.0
    assert [layout.names[k] for k in tip.com] == ["a_tip.com_x", "a_tip.com_y", "a_tip.com_z"]
    assert layout.names[tip.inertia[-1]] == "a_tip.izz" and layout.nominal[tip.inertia[-1]] == 0.04
    assert layout.damping == (30, 31) and list(layout.nominal[[30, 31]]) == [0.2, 0.7]


def test_robot_model_mass_matrix_equals_the_closed_form():
    """M about z and along b's path: j1 turns a, a_tip and b; j2 moves b along world y at
    q1 = 0 (a_tip is turned 90°), at 0.5 m from j1's axis."""
    model = build_robot_model(_arm())
    q2 = 0.1
    m11 = 0.01 + 1.0 * 0.1**2 + 0.04 + 2.0 * 0.5**2 + 0.005 + 0.5 * (0.5**2 + (0.2 + q2)**2)
    M_ref = np.array([[m11, 0.5 * 0.5], [0.5 * 0.5, 0.5]])
    for q1 in (0.0, 0.7):
        M = np.array(workspace(model).function("M")([q1, q2], model.param_nominal))
        assert np.allclose(M, M_ref, rtol=0, atol=1e-14)
    assert list(model.q_lower) == [-np.pi, -0.1] and list(model.q_upper) == [np.pi, 0.3]
    assert model.manifest_extra["effort_limits"] == [5.0, None]
    assert model.manifest_extra["python"] == {"file": "toy.py", "sha256": "0" * 64}


def _m11(q2):
    """The closed form's M[0, 0] at j2's position q2 [m]."""
    return 0.01 + 1.0 * 0.1**2 + 0.04 + 2.0 * 0.5**2 + 0.005 + 0.5 * (0.5**2 + (0.2 + q2)**2)


def test_a_locked_joint_is_fixed_at_its_position():
    """j2 locked at 0.1 m: M = m11(0.1), and the manifest says so."""
    model = build_robot_model(_arm(), lock={"j2": 0.1})
    assert model.n == 1 and model.manifest_extra["locked_joints"] == {"j2": 0.1}
    M = np.array(workspace(model).function("M")([0.7], model.param_nominal))
    assert np.allclose(M, [[_m11(0.1)]], rtol=0, atol=1e-14)
    assert "j2.damping" not in model.param_names and "b.mass" in model.param_names


def test_a_mimic_joint_is_projected_on_the_joint_it_copies():
    """j2 = 0.1 q1 + 0.05: M = sᵀ M_full(q2) s with s = (1, 0.1); N = ½ M′(q1) q̇1² (one
    coordinate, no gravity along the horizontal plane) + the damping (0.2 + 0.1² · 0.7) q̇1."""
    default = _arm().joints
    j2 = Joint("j2", JointKind.PRISMATIC, "a_tip", "b", translation=(0.2, 0, 0), damping=0.7,
               mimic=Mimic("j1", multiplier=0.1, offset=0.05))
    model = build_robot_model(_arm(joints=(j2, *default[1:])))
    q1 = 0.4
    q2, s = 0.1 * q1 + 0.05, np.array([1.0, 0.1])
    M_full = np.array([[_m11(q2), 0.25], [0.25, 0.5]])
    M = np.array(workspace(model).function("M")([q1], model.param_nominal))
    assert np.allclose(M, [[s @ M_full @ s]], rtol=0, atol=1e-14)
    N = np.array(workspace(model).function("N")([0.0], [1.0], model.param_nominal))
    M_prime = 0.1 * 0.5 * 2 * (0.2 + 0.05)                  # 0.1 · ∂m11/∂q2 at q2 = 0.05
    assert np.allclose(N, 0.5 * M_prime + 0.2 + 0.1**2 * 0.7, rtol=0, atol=1e-14)


def test_continuous_joint_has_no_limits():
    joints = (Joint("j1", JointKind.CONTINUOUS, "base", "a", axis=(0, 0, 1), lower=-1,
                    upper=1),)
    robot = RobotDescription(name="wheel", links=(Link("base"), _link("a", 1.0)),
                             joints=joints, source=SOURCE)
    model = build_robot_model(robot)
    assert list(model.q_lower) == [-np.pi] and list(model.q_upper) == [np.pi]


def _refused(joints, expected, links=None):
    robot = _arm(joints=joints)
    if links is not None:
        robot = RobotDescription(name="toy", links=links, joints=joints, source=SOURCE)
    with pytest.raises(RobotDescriptionError) as info:
        build_tree(robot)
    message = str(info.value)
    assert expected in message and "\n" not in message, message


REVOLUTE = JointKind.REVOLUTE


def test_a_self_loop_is_refused():
    _refused((Joint("j1", REVOLUTE, "base", "a"), Joint("j2", REVOLUTE, "a", "a")),
             "joint 'j2' is a loop: link 'a' is its own parent",
             links=(Link("base"), _link("a", 1.0)))


def test_a_cycle_is_refused_naming_its_joints():
    _refused((Joint("j1", REVOLUTE, "a", "b"), Joint("j2", REVOLUTE, "b", "a")),
             "joints 'j1', 'j2' form a loop (links a → b → a)",
             links=(_link("a", 1.0), _link("b", 1.0)))


def test_a_part_not_connected_to_the_root_is_refused():
    """base → a, and apart from it b ⇄ c with d hanging from c: once silently dropped."""
    links = (Link("base"), *(_link(n, 1.0) for n in "abcd"))
    _refused((Joint("j1", REVOLUTE, "base", "a"), Joint("j2", REVOLUTE, "b", "c"),
              Joint("j3", REVOLUTE, "c", "b"), Joint("j4", REVOLUTE, "c", "d")),
             "joints 'j2', 'j3' form a loop (links b → c → b), not connected to the root link "
             "'base'", links=links)


def test_two_parents_are_refused():
    _refused((Joint("j1", REVOLUTE, "base", "a"), Joint("j2", REVOLUTE, "a_tip", "a")),
             "link 'a' has two parents (joints 'j1' and 'j2')")


@pytest.mark.parametrize(("joints", "expected"), [
    ((Joint("j1", REVOLUTE, "base", "a"),), "toy.py: several root links: base, a_tip, b"),
    ((Joint("j1", REVOLUTE, "base", "nowhere"),), "joint 'j1': link 'nowhere' is not defined"),
    ((Joint("f1", JointKind.FIXED, "base", "a"), Joint("f2", JointKind.FIXED, "a", "a_tip"),
      Joint("f3", JointKind.FIXED, "a_tip", "b")), "toy.py: no movable joint"),
])
def test_other_trees_are_refused(joints, expected):
    _refused(joints, expected)


def test_a_massless_moving_subtree_is_refused():
    links = (Link("base"), _link("a", 1.0), Link("tip"))
    _refused((Joint("j1", REVOLUTE, "base", "a"), Joint("j2", REVOLUTE, "a", "tip")),
             "joint 'j2': the subtree it moves has no mass", links=links)
