"""Non-physical inertias: refused naming ``fix_inertia``; with it, repaired as MuJoCo's
balanceinertia does (each principal moment set to their mean), and the dynamics with the
repaired inertia equal Pinocchio's given the same numbers."""

from __future__ import annotations

import numpy as np
import pytest

from itogen.runtime.core.arguments import flag
from itogen.runtime.model.checks_urdf import pinocchio_model
from itogen.symbolic.dynamics.models import UrdfError, from_urdf
from itogen.symbolic.dynamics.models.urdf import rpy_matrix
from tests.symbolic.pinocchio_oracle import worst_errors

pin = pytest.importorskip("pinocchio")

#: Link a breaks the triangle inequality (principal moments ≈ 0.008, 0.012, 0.05), link b is
#: not positive semi-definite (≈ −0.0154, 0.02, 0.0454); b carries the fixed, physical c.
URDF = """<robot name="unbalanced">
  <link name="base"/>
  <link name="a"><inertial><origin xyz="0.1 0 0.05" rpy="0.3 0.2 0.1"/><mass value="1.5"/>
    <inertia ixx="0.01" ixy="0.002" ixz="0" iyy="0.01" iyz="0" izz="0.05"/></inertial></link>
  <link name="b"><inertial><origin xyz="0 0.05 0.2"/><mass value="0.8"/>
    <inertia ixx="0.01" ixy="0.03" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial></link>
  <link name="c"><inertial><origin xyz="0.02 0 0" rpy="0 0.4 0"/><mass value="0.3"/>
    <inertia ixx="0.002" ixy="0" ixz="0.0001" iyy="0.003" iyz="0" izz="0.004"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="10" velocity="1"/>
    <dynamics damping="0.1"/></joint>
  <joint name="j2" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0.3 0 0.1" rpy="0.5 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="1"/></joint>
  <joint name="c_fixed" type="fixed"><parent link="b"/><child link="c"/>
    <origin xyz="0 0.1 0.3" rpy="0 0 0.7"/></joint>
</robot>
"""
MEAN = {"a": (0.01 + 0.01 + 0.05) / 3, "b": (0.01 + 0.02 + 0.02) / 3}


@pytest.fixture
def path(tmp_path):
    file = tmp_path / "unbalanced.urdf"
    file.write_text(URDF)
    return file


def test_refused_naming_fix_inertia(path):
    with pytest.raises(UrdfError) as info:
        from_urdf(path)
    message = str(info.value)
    assert "link 'a': inertia violates the triangle inequality" in message, message
    assert "fix_inertia repairs it as MuJoCo's balanceinertia does" in message
    assert "--fix-inertia repairs it" in info.value.spelt(flag) and "\n" not in message
    path.write_text(URDF.replace('ixy="0.002"', 'ixy="0"').replace('izz="0.05"', 'izz="0.01"'))
    with pytest.raises(UrdfError, match=r"link 'b': inertia is not positive semi-definite .*"
                                        r"fix_inertia repairs it"):
        from_urdf(path)


def test_repair_is_the_mean_of_the_principal_moments_and_recorded(path):
    model = from_urdf(path, fix_inertia=True)
    names, theta = list(model.param_names), model.param_nominal
    for link, mean in MEAN.items():
        values = [theta[names.index(f"{link}.{k}")] for k in ("ixx", "ixy", "ixz", "iyy",
                                                              "iyz", "izz")]
        assert values == pytest.approx([mean, 0, 0, mean, 0, mean], abs=1e-15)
    repairs = model.manifest_extra["inertia_repairs"]
    assert list(repairs) == ["a", "b"]
    assert repairs["a"]["inertia"] == [0.01, 0.002, 0.0, 0.01, 0.0, 0.05]
    assert sum(repairs["b"]["principal_moments"]) == pytest.approx(3 * MEAN["b"])
    assert repairs["b"]["principal_moments"][0] < 0
    assert any("link 'a': inertia repaired" in n for n in model.manifest_extra["notes"])
    assert theta[names.index("c.ixz")] == 0.0001                # c is physical: as in the file


def _inertia(mass, xyz, rpy, matrix):
    """Pinocchio's inertia of a link in its own frame (inertial origin xyz, rpy)."""
    R = rpy_matrix(rpy)
    return pin.Inertia(mass, np.array(xyz, float), R @ np.asarray(matrix) @ R.T)


def test_dynamics_with_the_repaired_inertia_equal_pinocchio(path):
    """Pinocchio from the same file, then a's and b's inertias replaced by the repaired
    ones (b's body also carries c, placed by the fixed joint)."""
    model = from_urdf(path, fix_inertia=True)
    pm = pinocchio_model(str(path))
    c = pin.SE3(rpy_matrix([0, 0, 0.7]), np.array([0, 0.1, 0.3])).act(_inertia(
        0.3, [0.02, 0, 0], [0, 0.4, 0], [[0.002, 0, 0.0001], [0, 0.003, 0], [0.0001, 0, 0.004]]))
    pm.inertias[1] = _inertia(1.5, [0.1, 0, 0.05], [0.3, 0.2, 0.1], MEAN["a"] * np.eye(3))
    pm.inertias[2] = _inertia(0.8, [0, 0.05, 0.2], [0, 0, 0], MEAN["b"] * np.eye(3)) + c
    worst = worst_errors(model, pm, count=100)
    assert max(worst.values()) <= 1e-12, worst


def test_a_trace_that_is_not_positive_cannot_be_repaired(path):
    path.write_text(URDF.replace('ixx="0.01" ixy="0.03"', 'ixx="-0.05" ixy="0.03"'))
    with pytest.raises(UrdfError, match="link 'b': inertia cannot be repaired"):
        from_urdf(path, fix_inertia=True)
