"""The fixture zoo of public fixed-base robots: dynamics against Pinocchio, refusals, the table.

Every robot that loads today is checked as ``test_urdf.py`` checks its four (docs/urdf.md, "How well
it agrees with Pinocchio"): crba for M, nonLinearEffects plus the damping term for N, aba for the
forward dynamics, here at 20 random states inside the joint limits, to 1e-10 relative. The files
refused today are refused in one line naming the element. tests/fixtures/urdf/README.md lists every
file with its source, licence and structure, and runtime/robots/README.md the robots that ship in
the package; their tables together are checked against both lists.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from itogen.runtime.robots import robot_path
from itogen.symbolic.dynamics.models import UrdfError, from_urdf
from tests.helpers import FIXTURES, pinocchio_q, robot_urdf, workspace

pin = pytest.importorskip("pinocchio")

#: The zoo's two folders: the tests' own files and the robots the package ships.
FOLDERS = (FIXTURES, robot_path("ur5_robot").parent)
URDFS = sorted((p for folder in FOLDERS for p in folder.glob("*.urdf")), key=lambda p: p.stem)
#: The files that load, by stem, with the options they need (``from_urdf``'s keywords).
ZOO = {name: {} for name in (
    "double_pendulum", "chain_prismatic", "ur5_robot", "panda_arm", "kinova", "z1", "xarm7",
    "so100", "finger_edu", "asr_twodof", "solo", "baxter_arms", "panda", "baxter",
    "xarm7_gripper", "mimic_chain")} | {"allegro_right_hand": {"fix_inertia": True}}
#: The files refused without their options, with what the one-line refusal names.
REFUSED = {
    "allegro_right_hand": "link 'link_1.0': inertia violates the triangle inequality",
}
RTOL = 1e-10
N_STATES = 20


@pytest.fixture(scope="module", params=sorted(ZOO))
def robot(request):
    """The model and Pinocchio's, built as the manifest says it was made (mimic joints, locks,
    repaired inertias), with its viscous matrix D."""
    from itogen.runtime.model.checks_urdf import pinocchio_reference

    path = robot_urdf(request.param)
    model = from_urdf(path, **ZOO[request.param])
    return (model, *pinocchio_reference(str(path), model.manifest_extra))


def _states(model, rng):
    lo, hi = np.maximum(model.q_lower, -np.pi), np.minimum(model.q_upper, np.pi)
    for _ in range(N_STATES):
        yield (rng.uniform(lo, hi), rng.uniform(-2, 2, model.n), rng.uniform(-5, 5, model.n))


def _rel(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


def test_joint_order_is_pinocchios(robot):
    model, pm, _ = robot
    names = [pm.names[i] for i in range(1, pm.njoints)
             if pm.joints[i].shortname() != "JointModelMimic"]
    assert list(model.manifest_extra["joint_names"]) == names
    assert model.n == pm.nv


def test_crba_rnea_aba_equal_pinocchio(robot):
    from itogen.runtime.model.checks_urdf import _reference

    model, pm, D = robot
    M_f, N_f = workspace(model).function("M"), workspace(model).function("N")
    psi = workspace(model).function("psi")
    theta = model.param_nominal
    worst = {"M": 0.0, "N": 0.0, "aba": 0.0}
    for q, v, tau in _states(model, np.random.default_rng(0)):
        M_ref, N_ref, a_ref = _reference(pm, D, pinocchio_q(pm, q), v, tau)
        worst["M"] = max(worst["M"], _rel(np.array(M_f(q, theta)), M_ref))
        worst["N"] = max(worst["N"], _rel(np.array(N_f(q, v, theta)).ravel(), N_ref))
        a = np.array(psi(np.r_[q, v], tau, theta)).ravel()[model.n:]
        worst["aba"] = max(worst["aba"], _rel(a, a_ref))
    assert max(worst.values()) <= RTOL, worst


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_refused_without_its_options_in_one_line(name):
    with pytest.raises(UrdfError) as info:
        from_urdf(robot_urdf(name))
    message = str(info.value)
    assert REFUSED[name] in message and "\n" not in message, message
    assert "fix_inertia" in message          # the CLI spells it --fix-inertia


def _table():
    """Both READMEs' tables, one dict per row, keyed by the header's cells (the same in both)."""
    found = []
    for folder in FOLDERS:
        rows = [[cell.strip() for cell in line.strip().strip("|").split("|")]
                for line in (folder / "README.md").read_text().splitlines()
                if line.startswith("|") and not line.startswith("|-")]
        header, *body = rows
        found += [dict(zip(header, row, strict=True)) for row in body]
    return found


def test_readme_table_lists_every_fixture_as_the_tests_load_it():
    rows = [(row["file"].strip("`").removesuffix(".urdf"), row["loads today"]) for row in _table()]
    assert sorted(name for name, _ in rows) == [p.stem for p in URDFS]    # each listed once
    loads = dict(rows)
    assert {name for name, yes in loads.items() if yes == "yes"} == set(ZOO) - set(REFUSED)
    assert {name for name, yes in loads.items() if yes == "with --fix-inertia"} == set(REFUSED)


@pytest.mark.parametrize("path", URDFS, ids=lambda p: p.stem)
def test_fixture_names_its_source_and_a_licence_kept_beside_it(path):
    """Each file's opening comment gives its source and a LICENSE-*.txt that is in the folder,
    unless it was written for this project; no file keeps a mesh reference."""
    text = path.read_text()
    head, body = text[:text.index("<robot")], text[text.index("<robot"):]
    if "written for this project" not in head:
        assert "Source :" in head and "Commit :" in head, head
        licences = re.findall(r"LICENSE-[\w.-]+\.txt", head)
        assert licences and all((path.parent / name).is_file() for name in licences), licences
    assert not re.search(r"<mesh|package://|<visual|<collision|<gazebo|<transmission", body)


#: Forward kinematics and frame Jacobians against Pinocchio's, absolute [m, rad, or 1].
KINEMATICS_TOL = 1e-12


def test_every_link_placement_and_jacobian_equal_pinocchio(robot):
    """Each link's world placement and its frame Jacobian (LOCAL_WORLD_ALIGNED, [v; ω]), at 5
    random states, from the URDF in SX (symbolic/dynamics/models/link_kinematics.py) against
    Pinocchio's framesForwardKinematics and getFrameJacobian — mimic joints followed, locked
    joints held, the links fixed to the root constant."""
    from itogen.symbolic.dynamics.models.link_kinematics import link_functions

    model, pm, _ = robot
    data = pm.createData()
    rng = np.random.default_rng(4)
    lo, hi = np.maximum(model.q_lower, -np.pi), np.minimum(model.q_upper, np.pi)
    qs = [rng.uniform(lo, hi) for _ in range(5)]
    names = {pm.frames[i].name for i in range(pm.nframes)}
    assert set(model.link_names) <= names, set(model.link_names) - names
    worst = {"placement": 0.0, "jacobian": 0.0}
    for link in model.link_names:
        pose, jac = link_functions(model, link)
        fid = pm.getFrameId(link, pin.BODY)
        for q in qs:
            q_pin = pinocchio_q(pm, q)
            pin.computeJointJacobians(pm, data, q_pin)
            pin.framesForwardKinematics(pm, data, q_pin)
            ref = data.oMf[fid]
            R, p = (np.array(x) for x in pose(q))
            J_ref = pin.getFrameJacobian(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)
            worst["placement"] = max(worst["placement"], np.abs(R - ref.rotation).max(),
                                     np.abs(p.ravel() - ref.translation).max())
            worst["jacobian"] = max(worst["jacobian"],
                                    np.abs(np.array(jac(q)) - J_ref).max())
    assert max(worst.values()) <= KINEMATICS_TOL, worst


def test_an_unknown_link_is_refused_naming_the_links():
    from itogen.symbolic.dynamics.lagrangian import ModelError
    from itogen.symbolic.dynamics.models.link_kinematics import link_functions

    model = from_urdf(robot_urdf("double_pendulum"))
    with pytest.raises(ModelError, match=r"no link 'hand' in '2dof_planar'; its links: .*link2"):
        link_functions(model, "hand")


def test_rotations_snap_to_exact_entries_and_keep_orthogonal():
    """Angles within 1e-9 of k·π/6 give cos and sin of exactly 0, ±½, ±1; others are as
    computed; a rotation with one angle snapped and one not stays orthogonal to rounding."""
    from itogen.symbolic.dynamics.models.urdf import ROTATION_SNAP, rpy_matrix

    half_pi = float("1.5707963267948966")
    assert set(np.unique(rpy_matrix([half_pi, 0, -half_pi]))) <= {-1.0, 0.0, 1.0}
    assert rpy_matrix([0, 0, np.pi / 3 + 0.5 * ROTATION_SNAP])[0, 0] == 0.5
    off = np.pi / 2 + 2 * ROTATION_SNAP                     # beyond the tolerance: as it is
    assert np.array_equal(rpy_matrix([off, 0, 0]), rpy_matrix([off, 0, 0], None))
    assert np.array_equal(rpy_matrix([1.5708, 0, 0]), rpy_matrix([1.5708, 0, 0], None))
    R = rpy_matrix([0, -1.65806278845, -1.5707963259])     # the Allegro hand's, snapped yaw
    assert R[0, 0] == 0 and R[1, 1] == 0
    assert np.abs(R @ R.T - np.eye(3)).max() < 1e-15


@pytest.mark.parametrize("name", sorted(ZOO))
def test_snapping_moves_the_kinematics_by_no_more_than_it_states(name):
    """Against Pinocchio reading the file as written (its π/2 as rounded, not as snapped), each
    link's placement differs by at most the manifest's ``largest_change`` of a rotation entry
    times the snapped angles and the arm's reach (1 + Σ‖origin‖ [m]), plus the kinematics'
    own 1e-12; a file with nothing snapped, by 1e-12 alone."""
    from itogen.symbolic.dynamics.models.link_kinematics import link_functions
    from itogen.symbolic.dynamics.models.urdf import ROTATION_SNAP, read_urdf

    path = robot_urdf(name)
    model = from_urdf(path, **ZOO[name])
    snaps = model.manifest_extra.get("rotation_snaps") or {"angles": 0, "largest_change": 0.0}
    assert snaps["largest_change"] <= ROTATION_SNAP
    reach = 1 + sum(np.linalg.norm(j.translation) for j in read_urdf(path).joints)
    bound = KINEMATICS_TOL + snaps["angles"] * snaps["largest_change"] * reach
    pm = pin.buildModelFromUrdf(str(path), mimic=bool(model.manifest_extra.get("mimic_joints")))
    if model.manifest_extra.get("locked_joints") or pm.nv != model.n:
        pytest.skip("the raw file's model is not the reduced one this compares")
    data, rng = pm.createData(), np.random.default_rng(5)
    lo, hi = np.maximum(model.q_lower, -np.pi), np.minimum(model.q_upper, np.pi)
    worst = 0.0
    for link in model.link_names:
        pose, _ = link_functions(model, link)
        fid = pm.getFrameId(link, pin.BODY)
        for q in (rng.uniform(lo, hi) for _ in range(2)):
            pin.framesForwardKinematics(pm, data, pinocchio_q(pm, q))
            R, p = (np.array(x) for x in pose(q))
            worst = max(worst, np.abs(R - data.oMf[fid].rotation).max(),
                        np.abs(p.ravel() - data.oMf[fid].translation).max())
    assert worst <= bound, (worst, bound, snaps)
