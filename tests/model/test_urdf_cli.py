"""``--urdf`` on the command line: generate, simulate with the default scenario, refusals."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import robot_urdf, run_itogen
from tests.test_cli import assert_user_error

PENDULUM = robot_urdf("double_pendulum")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A cache of the module's own, so that the URDF's code is generated here once."""
    path = tmp_path_factory.mktemp("urdf-cache")
    old = os.environ.get("ITOGEN_CACHE_DIR")
    os.environ["ITOGEN_CACHE_DIR"] = str(path)
    yield path
    if old is None:
        del os.environ["ITOGEN_CACHE_DIR"]
    else:
        os.environ["ITOGEN_CACHE_DIR"] = old


def test_generate_writes_joint_names_and_the_urdf_hash(tmp_path):
    import hashlib

    proc = run_itogen("generate", "--urdf", robot_urdf("chain_prismatic"), "--out", tmp_path,
                  cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    manifest = json.loads((tmp_path / "itogen_test_chain" / "manifest.json").read_text())
    assert manifest["joint_names"] == ["j1", "j2", "j3"]
    assert manifest["urdf"]["sha256"] == hashlib.sha256(
        robot_urdf("chain_prismatic").read_bytes()).hexdigest()
    assert manifest["effort_limits"] == [20.0, 50.0, 10.0]
    assert manifest["q_lower"][1] == pytest.approx(-0.2)
    check = run_itogen("generate", "--urdf", robot_urdf("chain_prismatic"), "--out", tmp_path,
                   "--check", cwd=tmp_path)
    assert check.returncode == 0, check.stdout + check.stderr


def test_simulate_urdf_default_scenario_fixed_law(tmp_path, cache):
    proc = run_itogen("simulate", "--urdf", PENDULUM, "--law", "fixed", "--seeds", "2", "--json",
                  "--executor", "serial", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["diverged"] == 0 and summary["scenario"] == "default"
    # Within the zoo's 10 mrad on every joint (2.2 mrad measured: the default's acceleration
    # noise σ_a, not Test A's torque noise, which gave this light pendulum 11 mrad).
    assert max(summary["rms_position"]["mean"]) < 0.01
    again = run_itogen("simulate", "--urdf", PENDULUM, "--law", "fixed", "--seeds", "1", "--json",
                   "--executor", "serial", cwd=tmp_path)
    assert "generating code" not in again.stderr            # generated once, then cached


HEAVY_ARM = """<robot name="heavy_arm"><link name="base"/>
<link name="arm"><inertial><origin xyz="0 0 -0.1"/><mass value="1"/>
<inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial></link>
<joint name="shoulder" type="revolute"><parent link="base"/><child link="arm"/>
<axis xyz="0 1 0"/><limit lower="0" upper="3.14159" effort="1.2" velocity="5"/></joint>
</robot>"""


def test_default_centre_moves_where_the_middle_needs_most_of_the_bound(tmp_path, cache, capsys):
    """A 1 kg arm whose range's middle holds it horizontal (0.98 of its 1.2 N·m bound): the
    default reference is centred where holding still takes less, and says so."""
    import numpy as np

    from itogen.runtime.core import robot_defaults as fit
    from itogen.runtime.core.loader import load
    from itogen.runtime.core.scenario import scenario_and_model

    path = tmp_path / "heavy_arm.urdf"
    path.write_text(HEAVY_ARM)
    scenario, folder = scenario_and_model(None, str(path))
    gen, ref = load(folder), scenario.data["reference"]
    assert fit.gravity_share(gen, [np.pi / 2], [1.2])[0] == pytest.approx(9.81 * 0.1 / 1.2)
    assert ref["offset"][0] < np.pi / 2 - 0.3                   # away from the middle
    assert ref["offset"][0] - ref["amplitude"][0] >= -1e-12       # the reference stays in range
    assert np.all(fit.reference_torque(gen, ref) <= fit.EFFORT_SHARE * 1.2)
    assert ref["amplitude"][0] > 0.1                             # not shrunk to nothing
    assert "centre moved" in scenario.data["description"]
    assert "default scenario: centre moved" in capsys.readouterr().err


def test_c_example_from_urdf(tmp_path, cache):
    proc = run_itogen("c-example", "--urdf", PENDULUM, "--law", "fixed", "--out", tmp_path / "c",
                  "--samples", "50", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "#define N 2" in (tmp_path / "c" / "law.h").read_text()


@pytest.mark.parametrize(("text", "needle"), [
    ("", "is empty"),
    ("<robot", "not XML"),
    ('<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="floating">'
     '<parent link="a"/><child link="b"/></joint></robot>', "joint 'j': floating"),
])
def test_bad_urdf_exits_2_in_one_line_and_writes_nothing(tmp_path, text, needle):
    bad = tmp_path / "bad.urdf"
    bad.write_text(text)
    out = tmp_path / "out"
    proc = run_itogen("generate", "--urdf", bad, "--out", out, cwd=tmp_path)
    assert_user_error(proc, needle)
    assert not out.exists()


def test_missing_urdf_is_one_line(tmp_path):
    assert_user_error(run_itogen("simulate", "--urdf", tmp_path / "none.urdf", cwd=tmp_path),
                      "does not exist")


def test_check_urdf_runs_the_urdf_checks(tmp_path):
    proc = run_itogen("check", "--urdf", robot_urdf("chain_prismatic"), "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    names = [c["name"] for c in json.loads(proc.stdout)["checks"]]
    assert any(n.startswith("urdf_equals_pinocchio") for n in names)
    assert any(n.startswith("casadi_equals_sympy") for n in names)


def test_estimate_urdf_recovers_the_default_gains(tmp_path, cache):
    """The default master–slave scenario's Kp = 100 I, Kd = 14 I, within 4 CRLB std."""
    proc = run_itogen("estimate", "--urdf", PENDULUM, "--samples", "20000", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    import numpy as np

    for key, true in (("Kp", 100.0), ("Kd", 14.0)):
        est, std = np.array(r[key]), np.array(r["crlb_std"][key])
        assert np.all(np.abs(est - true * np.eye(2)) <= 4 * std), (key, est, std)


def test_scenario_file_may_name_a_urdf(tmp_path, cache):
    scenario = tmp_path / "pendulum.toml"
    scenario.write_text(f'model = "{PENDULUM}"\nduration = 0.5\ntau_max = [50.0, 20.0]\n'
                        "[workbook]\nkp = [1.0, 1.0]\nkd = [0.1, 0.1]\n")
    proc = run_itogen("simulate", "--scenario", scenario, "--law", "fixed", "--seeds", "1",
                  "--json", "--executor", "serial", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["diverged"] == 0


@pytest.mark.parametrize(("command", "path", "message"), [
    ("simulate", "/dev/null", "not a regular file"),
    ("check", "TEXT", "not a .urdf file"),
    ("check", "FOLDER", "a folder"),
])
def test_urdf_that_is_not_a_urdf_file_is_one_line(tmp_path, command, path, message):
    if path == "TEXT":
        (tmp_path / "robot.txt").write_text("<robot/>")
        path = str(tmp_path / "robot.txt")
    path = str(tmp_path) if path == "FOLDER" else path
    proc = run_itogen(command, "--urdf", path, cwd=tmp_path)
    assert_user_error(proc, message)


# -- mimic joints, --lock and --fix-inertia ----------------------------------------------------

PANDA = robot_urdf("panda")


def _unbalanced(tmp_path) -> Path:
    """A two-joint robot whose link a breaks the triangle inequality."""
    from tests.symbolic.test_urdf_inertia import URDF

    path = tmp_path / "unbalanced.urdf"
    path.write_text(URDF)
    return path


def test_generate_records_the_mimic_joints(tmp_path):
    """The manifest names each mimic joint's leader, multiplier and offset (the fixture's
    two, other than 1 and 0; Pinocchio checks the Panda's finger in ``test_zoo``)."""
    proc = run_itogen("generate", "--urdf", robot_urdf("mimic_chain"), "--out", tmp_path,
                      cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    manifest = json.loads((tmp_path / "mimic_chain" / "manifest.json").read_text())
    assert manifest["joint_names"] == ["j1", "j3"] and manifest["n"] == 2
    assert manifest["mimic_joints"] == {
        "j2": {"joint": "j1", "multiplier": -1.5, "offset": 0.3},
        "j4": {"joint": "j3", "multiplier": 2.0, "offset": -0.1}}


def test_generate_with_lock_and_fix_inertia_reaches_the_model(tmp_path):
    proc = run_itogen("generate", "--urdf", _unbalanced(tmp_path), "--fix-inertia", "--lock",
                  "j2=0.3", "--out", tmp_path / "out", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "itogen: note: link 'a': inertia repaired" in proc.stderr
    manifest = json.loads((tmp_path / "out" / "unbalanced" / "manifest.json").read_text())
    assert manifest["joint_names"] == ["j1"] and manifest["locked_joints"] == {"j2": 0.3}
    assert list(manifest["inertia_repairs"]) == ["a", "b"]


def test_simulate_with_lock_and_fix_inertia_reaches_the_model(tmp_path, cache):
    path = _unbalanced(tmp_path)
    assert_user_error(run_itogen("simulate", "--urdf", path, "--law", "fixed", cwd=tmp_path),
                      "--fix-inertia repairs it as MuJoCo's balanceinertia does")
    for lock in ("j2", "j2=0.3"):
        proc = run_itogen("simulate", "--urdf", path, "--fix-inertia", "--lock", lock, "--law",
                      "fixed", "--seeds", "1", "--json", "--executor", "serial", cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
        assert json.loads(proc.stdout)["diverged"] == 0
    manifests = sorted(cache.glob("urdf/*/*-*/unbalanced/manifest.json"))
    locks = [json.loads(m.read_text())["locked_joints"] for m in manifests]
    assert sorted(lk["j2"] for lk in locks) == [0.0, 0.3]     # two locks, two folders


def test_cache_key_holds_the_options():
    from itogen.runtime.core.urdf import cache_key

    data = PENDULUM.read_bytes()
    plain = cache_key(data)
    assert plain == __import__("hashlib").sha256(data).hexdigest()[:16]
    keys = {plain, cache_key(data, fix_inertia=True), cache_key(data, lock={"joint1": 0.1}),
            cache_key(data, lock={"joint1": 0.2}), cache_key(data, lock={"joint1": None})}
    assert len(keys) == 5 and all(k.startswith(plain) for k in keys)
    assert cache_key(data, lock={"a": 1.0, "b": 2.0}) == cache_key(data, lock={"b": 2.0, "a": 1.0})


@pytest.mark.parametrize(("args", "needle"), [
    (("generate", "--model", "planar2", "--lock", "j1"), "--lock and --fix-inertia apply to"),
    (("simulate", "--scenario", "test-a", "--fix-inertia"), "--lock and --fix-inertia apply to"),
    (("generate", "--urdf", PANDA, "--lock", "nope"), "--lock: 'nope' is not a movable joint"),
    (("generate", "--urdf", PANDA, "--lock", "panda_joint1=x"), "VALUE must be a number"),
])
def test_lock_and_fix_inertia_misuse_is_one_line(tmp_path, args, needle):
    assert_user_error(run_itogen(*args, "--out", tmp_path / "out", cwd=tmp_path)
                      if args[0] == "generate" else run_itogen(*args, cwd=tmp_path), needle)
    assert not (tmp_path / "out").exists()


def test_check_urdf_with_lock_compares_pinocchios_reduced_model(tmp_path):
    proc = run_itogen("check", "--urdf", PANDA, "--lock", "panda_joint4", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    checks = {c["name"]: c for c in json.loads(proc.stdout)["checks"]}
    assert checks["urdf_equals_pinocchio[panda]"]["passed"]


GENERATE = """
import sys
from itogen.runtime.core.urdf import generated_for_urdf
print(generated_for_urdf(sys.argv[1]))
"""


def test_two_processes_generate_a_urdfs_model_once(tmp_path):
    """Two commands that want the same URDF's model on a cold cache: one generates it, the
    other waits for it under the cache's lock and reads the whole folder."""
    env = {**os.environ, "ITOGEN_CACHE_DIR": str(tmp_path / "cache")}
    procs = [subprocess.Popen([sys.executable, "-c", GENERATE, str(PENDULUM)], cwd=tmp_path,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=env) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err for _, err in outs]
    assert len({out.strip() for out, _ in outs}) == 1
    assert sum(err.count("itogen: generating code for") for _, err in outs) == 1, outs
