"""Locked joints: a joint held at a position is a fixed joint there, as Pinocchio's
``buildReducedModel(model, joints, q_ref)`` makes it; the manifest records the locks."""

from __future__ import annotations

import numpy as np
import pytest

from itogen.runtime.core.arguments import flag
from itogen.runtime.model.checks_urdf import pinocchio_model
from itogen.symbolic.dynamics.models import UrdfError, from_urdf
from tests.helpers import robot_urdf
from tests.symbolic.pinocchio_oracle import worst_errors

pin = pytest.importorskip("pinocchio")

RTOL = 1e-12
#: (file, lock as given, each locked joint's position [rad or m]; None: the middle of its range)
CASES = {
    "ur5": ("ur5_robot", {"shoulder_lift_joint": -0.7, "wrist_2_joint": None},
            {"shoulder_lift_joint": -0.7, "wrist_2_joint": 0.0}),
    "panda_arm": ("panda_arm", {"panda_joint4": None, "panda_joint7": 0.5},
                  {"panda_joint4": (-3.0718 - 0.0698) / 2, "panda_joint7": 0.5}),
    "panda_fingers": ("panda", {"panda_finger_joint1": 0.02},
                      {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02}),
}


def _reduced_pinocchio(path, positions):
    """Pinocchio's model with the joints of ``positions`` locked there (the rest of q_ref
    arbitrary: it places nothing)."""
    full = pinocchio_model(str(path))
    q_ref = np.random.default_rng(5).uniform(-0.5, 0.5, full.nq)
    ids = []
    for name, value in positions.items():
        ids.append(full.getJointId(name))
        q_ref[full.joints[ids[-1]].idx_q] = value
    return pin.buildReducedModel(full, ids, q_ref)


@pytest.mark.parametrize("case", sorted(CASES))
def test_locked_dynamics_equal_pinocchios_reduced_model(case):
    file, lock, positions = CASES[case]
    path = robot_urdf(file)
    model = from_urdf(path, lock=lock)
    pm = _reduced_pinocchio(path, positions)
    assert model.manifest_extra["joint_names"] == [pm.names[i] for i in range(1, pm.njoints)]
    assert model.manifest_extra["locked_joints"] == pytest.approx(positions)
    worst = worst_errors(model, pm, count=50)
    assert max(worst.values()) <= RTOL, worst


def test_locking_the_joint_a_mimic_copies_locks_both():
    model = from_urdf(robot_urdf("panda"), lock={"panda_finger_joint1": None})
    assert model.n == 7 and "mimic_joints" not in model.manifest_extra
    assert model.manifest_extra["locked_joints"] == {"panda_finger_joint1": 0.02,
                                                     "panda_finger_joint2": 0.02}
    assert "panda_finger_joint1.damping" not in model.param_names
    assert "panda_leftfinger.mass" in model.param_names           # its links stay in θ


@pytest.mark.parametrize(("lock", "expected"), [
    ({"nope": 0.0}, "lock: 'nope' is not a movable joint (movable joints: panda_joint1, "
                    "panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, "
                    "panda_joint7, panda_finger_joint1, panda_finger_joint2)"),
    ({"panda_hand_joint": None}, "lock: 'panda_hand_joint' is not a movable joint"),
    ({"panda_finger_joint2": 0.01}, "lock: joint 'panda_finger_joint2' mimics "
                                    "'panda_finger_joint1'; lock that one"),
    ({"panda_joint4": 0.5}, "lock: 0.5 is outside joint 'panda_joint4''s limits "
                            "[-3.0718, -0.0698]"),
    ({"panda_joint1": float("nan")}, "lock: nan is outside joint 'panda_joint1''s limits"),
])
def test_bad_locks_are_refused_in_one_line(lock, expected):
    with pytest.raises(UrdfError) as info:
        from_urdf(robot_urdf("panda"), lock=lock)
    message = str(info.value)
    assert expected in message and "\n" not in message, message
    assert info.value.spelt(flag).startswith("--lock: ")


def test_an_unlimited_joint_locks_at_zero_by_default(tmp_path):
    path = tmp_path / "r.urdf"
    path.write_text(robot_urdf("chain_prismatic").read_text().replace(
        'name="j1" type="revolute"', 'name="j1" type="continuous"'))
    model = from_urdf(path, lock={"j1": None, "j2": None})
    assert model.manifest_extra["locked_joints"] == pytest.approx({"j1": 0.0, "j2": 0.05})
    assert model.manifest_extra["joint_names"] == ["j3"]
