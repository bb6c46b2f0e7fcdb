"""URDF robots: dynamics against Pinocchio, the sympy twin, θ, and bad files.

Pinocchio is the independent numeric oracle (docs/urdf.md): crba for M,
nonLinearEffects plus the damping term for N, aba for the forward dynamics, at 100 random
states inside the joint limits of each fixture, to 1e-10 relative.
"""

from __future__ import annotations

import numpy as np
import pytest

from itogen.runtime.model.checks_urdf import pinocchio_model
from itogen.symbolic.dynamics.models import UrdfError, from_urdf
from itogen.symbolic.dynamics.models.kinematic_tree import build_tree
from itogen.symbolic.dynamics.models.urdf import read_urdf
from tests.helpers import robot_urdf, workspace

pin = pytest.importorskip("pinocchio")

ROBOTS = ["double_pendulum", "chain_prismatic", "ur5_robot", "panda_arm"]
RTOL = 1e-10
N_STATES = 100


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    path = robot_urdf(request.param)
    model = from_urdf(path)
    pm = pinocchio_model(str(path))
    return path, model, pm


def _states(model, rng):
    lo, hi = np.maximum(model.q_lower, -np.pi), np.minimum(model.q_upper, np.pi)
    for _ in range(N_STATES):
        yield (rng.uniform(lo, hi), rng.uniform(-2, 2, model.n), rng.uniform(-5, 5, model.n))


def _rel(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


def test_joint_order_and_names_are_pinocchios(robot):
    _, model, pm = robot
    assert list(model.manifest_extra["joint_names"]) == [pm.names[i] for i in range(1, pm.njoints)]
    assert model.n == pm.nv


def test_crba_rnea_aba_equal_pinocchio(robot):
    _, model, pm = robot
    data = pm.createData()
    M_f, N_f = workspace(model).function("M"), workspace(model).function("N")
    psi = workspace(model).function("psi")
    theta = model.param_nominal
    worst = {"M": 0.0, "N": 0.0, "aba": 0.0}
    for q, v, tau in _states(model, np.random.default_rng(0)):
        M_ref = pin.crba(pm, data, q)
        M_ref = np.triu(M_ref) + np.triu(M_ref, 1).T
        N_ref = pin.nonLinearEffects(pm, data, q, v) + pm.damping * v
        a_ref = pin.aba(pm, data, q, v, tau - pm.damping * v)
        worst["M"] = max(worst["M"], _rel(np.array(M_f(q, theta)), M_ref))
        worst["N"] = max(worst["N"], _rel(np.array(N_f(q, v, theta)).ravel(), N_ref))
        a = np.array(psi(np.r_[q, v], tau, theta)).ravel()[model.n:]
        worst["aba"] = max(worst["aba"], _rel(a, a_ref))
    assert max(worst.values()) <= RTOL, worst


def test_theta_changes_the_dynamics_without_regeneration(robot):
    """Doubling the first moving link's mass in θ equals Pinocchio with that link counted
    twice in joint 1's body."""
    path, model, pm = robot
    link = build_tree(read_urdf(path)).bodies[0][0].link    # the first joint's child link
    inertial = link.inertial
    theta = model.param_nominal.copy()
    theta[list(model.param_names).index(f"{link.name}.mass")] *= 2
    I_link = inertial.rotation @ inertial.matrix @ inertial.rotation.T
    # Doubling the mass alone: the same centre of mass, the rotational inertia unchanged.
    pm.inertias[1] = pm.inertias[1] + pin.Inertia(inertial.mass, inertial.com, 0 * I_link)
    try:
        data = pm.createData()
        for q, _, _ in list(_states(model, np.random.default_rng(1)))[:10]:
            M_ref = pin.crba(pm, data, q)
            M_ref = np.triu(M_ref) + np.triu(M_ref, 1).T
            assert _rel(np.array(workspace(model).function("M")(q, theta)), M_ref) <= RTOL
    finally:
        pm.inertias[1] = pm.inertias[1] + pin.Inertia(-inertial.mass, inertial.com, 0 * I_link)


@pytest.mark.parametrize("name", ["double_pendulum", "chain_prismatic"])
def test_sympy_twin_equals_crba_rnea(name):
    """The Lagrangian of the same URDF energies, differentiated by sympy, equals CRBA/RNEA."""
    model = from_urdf(robot_urdf(name))
    M_sym, N_sym = model.sympy_functions()
    rng = np.random.default_rng(2)
    theta = model.param_nominal
    for q, v, _ in list(_states(model, rng))[:20]:
        M = np.array(workspace(model).function("M")(q, theta))
        N = np.array(workspace(model).function("N")(q, v, theta)).ravel()
        assert _rel(np.array(M_sym(q, theta), float), M) <= 1e-12
        assert _rel(np.array(N_sym(q, v, theta), float).ravel(), N) <= 1e-12


def test_theta_names_nominal_box_and_limits():
    model = from_urdf(robot_urdf("chain_prismatic"))
    names = list(model.param_names)
    assert "link1.mass" in names and "link2b.com_x" in names and "j3.damping" in names
    assert model.param_nominal[names.index("j3.damping")] == pytest.approx(0.05)
    assert np.allclose(model.param_halfwidth, 0.1 * np.abs(model.param_nominal))
    assert model.q_lower[1] == pytest.approx(-0.2) and model.q_upper[1] == pytest.approx(0.3)
    assert model.name == "itogen_test_chain"
    pend = from_urdf(robot_urdf("double_pendulum"))     # limits all zero: ±π
    assert np.allclose(pend.q_lower, -np.pi) and np.allclose(pend.q_upper, np.pi)


def test_speed_and_effort_limits_are_read():
    """UR5's <limit velocity="3.15" effort="150"> (the first joint's) reach the description."""
    from itogen.symbolic.dynamics.models.urdf import read_urdf

    joints = {j.name: j for j in read_urdf(robot_urdf("ur5_robot")).joints}
    assert joints["shoulder_pan_joint"].velocity == pytest.approx(3.15)
    assert joints["shoulder_pan_joint"].effort == pytest.approx(150.0)


# -- bad URDFs: one line naming the element ---------------------------------------------------

GOOD_LINK = ('<link name="{n}"><inertial><mass value="1"/><origin xyz="0 0 0.1"/>'
             '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>'
             '</inertial></link>')


def _joint(name, kind, parent, child, extra=""):
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<axis xyz="0 0 1"/>{extra}</joint>')


def _robot(*parts):
    return '<robot name="bad">' + "".join(parts) + "</robot>"


BASE = '<link name="base"/>'
BAD = {
    "empty": ("", "is empty"),
    "not xml": ("<robot><link", "not XML"),
    "not robot": ("<sdf/>", "not <robot>"),
    "two parents": (_robot(BASE, GOOD_LINK.format(n="a"), GOOD_LINK.format(n="b"),
                           _joint("j1", "revolute", "base", "a"),
                           _joint("j2", "revolute", "b", "a")), "two parents"),
    "loop": (_robot(GOOD_LINK.format(n="a"), GOOD_LINK.format(n="b"),
                    _joint("j1", "revolute", "a", "b"), _joint("j2", "revolute", "b", "a")),
             "joints 'j1', 'j2' form a loop (links a → b → a)"),
    "self-loop": (_robot(BASE, GOOD_LINK.format(n="a"), _joint("j1", "revolute", "base", "a"),
                         _joint("j2", "revolute", "a", "a")),
                  "joint 'j2' is a loop: link 'a' is its own parent"),
    "part not connected": (_robot(BASE, *(GOOD_LINK.format(n=n) for n in "abc"),
                                  _joint("j1", "revolute", "base", "a"),
                                  _joint("j2", "revolute", "b", "c"),
                                  _joint("j3", "revolute", "c", "b")),
                           "joints 'j2', 'j3' form a loop (links b → c → b), not connected "
                           "to the root link 'base'"),
    "floating": (_robot(BASE, GOOD_LINK.format(n="a"), _joint("j1", "floating", "base", "a")),
                 "floating joints are not supported"),
    "planar": (_robot(BASE, GOOD_LINK.format(n="a"), _joint("j1", "planar", "base", "a")),
               "planar joints"),
    "unknown type": (_robot(BASE, GOOD_LINK.format(n="a"), _joint("j1", "ball", "base", "a")),
                     "unknown joint type 'ball'"),
    "mimic of nothing": (_robot(BASE, GOOD_LINK.format(n="a"), GOOD_LINK.format(n="b"),
                                _joint("j1", "revolute", "base", "a"),
                                _joint("j2", "revolute", "a", "b", '<mimic joint="j9"/>')),
                         "joint 'j2': mimics 'j9', not a joint"),
    "negative mass": (_robot(BASE, GOOD_LINK.format(n="a").replace('value="1"', 'value="-1"'),
                             _joint("j1", "revolute", "base", "a")), "link 'a': negative mass"),
    "not psd": (_robot(BASE, GOOD_LINK.format(n="a").replace('ixy="0"', 'ixy="0.5"'),
                       _joint("j1", "revolute", "base", "a")), "not positive semi-definite"),
    "triangle": (_robot(BASE, GOOD_LINK.format(n="a").replace('izz="0.01"', 'izz="0.05"'),
                        _joint("j1", "revolute", "base", "a")), "triangle inequality"),
    "massless subtree": (_robot(BASE, GOOD_LINK.format(n="a"), '<link name="tip"/>',
                                _joint("j1", "revolute", "base", "a"),
                                _joint("j2", "revolute", "a", "tip")),
                         "joint 'j2': the subtree it moves has no mass"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_urdf_is_refused_in_one_line(tmp_path, case):
    text, expected = BAD[case]
    path = tmp_path / "robot.urdf"
    path.write_text(text)
    with pytest.raises(UrdfError) as info:
        from_urdf(path)
    message = str(info.value)
    assert expected in message and "\n" not in message, message


def test_missing_urdf_is_refused(tmp_path):
    with pytest.raises(UrdfError, match="does not exist"):
        from_urdf(tmp_path / "nope.urdf")


def test_psi_jac_by_inverse_dynamics_equals_central_differences(robot):
    """psi_jac from ∂RNEA (−M⁻¹ ∂ID/∂x at q̈ = F) against central differences of psi."""
    _, model, _ = robot
    psi, jac = workspace(model).function("psi"), workspace(model).function("psi_jac")
    theta, h = model.param_nominal, 1e-6
    for q, v, tau in list(_states(model, np.random.default_rng(4)))[:5]:
        x = np.r_[q, v]
        J = np.array(jac(x, tau, theta))
        J_fd = np.column_stack([
            (np.array(psi(x + e, tau, theta)) - np.array(psi(x - e, tau, theta))).ravel() / (2 * h)
            for e in np.eye(x.size) * h])
        assert _rel(J, J_fd) <= 1e-6
