"""Scenario files (runtime/core/scenario.py): validation with one-line errors naming the key."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import pytest

from itogen.runtime.core.scenario import SCENARIO_DIR, ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[2]

#: (TOML text, text the error message must contain): one bad key each.
BAD = {
    "unknown_top_level": ("foo = 1\n", "'foo'"),
    "unknown_in_table": ("[gain]\nfoo = 1\n", "'gain.foo'"),
    "wrong_shape": ("[reference]\namplitude = [0.1, 0.2, 0.3]\n", "'reference.amplitude'"),
    "wrong_shape_scalar": ("[workbook]\nkp = 1.79\n", "'workbook.kp'"),
    "negative_r_var": ("r_var = -1\n", "'r_var'"),
    "zero_r_var": ("r_var = 0.0\n", "'r_var'"),
    "negative_sigma_w": ("sigma_w = -1\n", "'sigma_w'"),
    "negative_p_position": ("[initial]\np_position = -1\n", "'initial.p_position'"),
    "negative_p_velocity": ("[initial]\np_velocity = -1e-4\n", "'initial.p_velocity'"),
    "non_number": ('dt = "fast"\n', "'dt'"),
    "boolean_number": ("tau_max = true\n", "'tau_max'"),
    "non_number_in_list": ('[reference]\nphase = [0.0, "x"]\n', "'reference.phase'"),
    "nan": ("duration = nan\n", "'duration'"),
    "infinite_in_list": ("[reference]\noffset = [0.0, inf]\n", "'reference.offset'"),
    "unknown_observer": ('observer = "particle"\n', "'observer'"),
    "unknown_energy": ('[gain]\nE = "lots"\n', "'gain.E'"),
    "table_as_value": ("gain = 3\n", "'gain'"),
    "unknown_model": ('model = "nope"\n', "'model'"),
    "duration_below_dt": ("duration = 1e-4\n", "'duration'"),
}


def write(tmp_path, text, name="bad.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("case", BAD)
def test_bad_key_is_refused_naming_it(tmp_path, case):
    text, needle = BAD[case]
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    message = str(info.value)
    assert needle in message, message
    assert str(path) in message and "\n" not in message


def test_invalid_toml_is_refused(tmp_path):
    path = write(tmp_path, "dt = = 1\n")
    with pytest.raises(ScenarioError, match="not valid TOML") as info:
        load_scenario(str(path))
    assert str(path) in str(info.value)


@pytest.mark.parametrize("name", ["missing.toml", "elsewhere/missing.toml"])
def test_missing_file_is_refused(tmp_path, name):
    path = tmp_path / name
    with pytest.raises(ScenarioError, match="does not exist") as info:
        load_scenario(str(path))
    assert str(path) in str(info.value)


def test_unknown_builtin_name_is_refused():
    with pytest.raises(ScenarioError, match="unknown scenario 'test-c'"):
        load_scenario("test-c")


def test_partial_file_inherits_test_a_defaults(tmp_path):
    full = load_scenario("test-a")
    partial = load_scenario(str(write(tmp_path, "r_var = 2.5e-6\n", "partial.toml")))
    expected = copy.deepcopy(full.data)
    expected["r_var"] = 2.5e-6
    # A file that names nothing is named after itself, not after the defaults it inherits.
    expected["name"], expected["description"] = "partial", "scenario file partial.toml"
    assert partial.data == expected
    assert partial.data["observer"] == "cd-ekf"


def test_partial_table_inherits_the_rest_of_the_table(tmp_path):
    sc = load_scenario(str(write(tmp_path, "[gain]\nomega0 = 30\n", "gain.toml")))
    default = load_scenario("test-a").data["gain"]
    assert sc.data["gain"] == default | {"omega0": 30.0}
    assert sc.energy(2) == 2 * (30.0**4 + 4 * 0.7**2 * 30.0**2)  # "matched" follows ω0


@pytest.mark.parametrize("name", ["test-a", "test-b"])
def test_builtin_scenarios_match_the_thesis(name):
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.data["r_var"] == {"test-a": 1e-7, "test-b": 1e-5}[name]   # §4.7
    assert sc.n_samples == 10_000 and sc.data["dt"] == 1e-3
    assert sc.source == str(SCENARIO_DIR / f"{name}.toml")


def test_ctrl_vector_follows_the_manifest_layout():
    sc = load_scenario("test-b")
    layout = [("r_var", 1), ("wb_kp", 2), ("Q_t", 16), ("E", 1)]
    v = sc.ctrl_vector(layout, 2)
    assert v[0] == 1e-5 and list(v[1:3]) == [1.79, 0.6]
    assert list(v[3:19]) == [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]
    assert v[19] == 2 * (20.0**4 + 4 * 0.7**2 * 20.0**2)
    with pytest.raises(ScenarioError, match="wb_kp has 2 values, expected 3"):
        sc.ctrl_vector([("wb_kp", 3)], 2)


@pytest.mark.parametrize("case", ["negative_r_var", "unknown_in_table", "invalid", "missing"])
def test_cli_reports_a_bad_scenario_in_one_line(tmp_path, case):
    if case == "invalid":
        path, needle = write(tmp_path, "dt = = 1\n"), "not valid TOML"
    elif case == "missing":
        path, needle = tmp_path / "missing.toml", "does not exist"
    else:
        path, needle = write(tmp_path, BAD[case][0]), BAD[case][1]
    proc = subprocess.run([sys.executable, "-m", "itogen.runtime.cli", "simulate", "--scenario",
                           str(path), "--seeds", "1"], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("itogen: error: ") and needle in lines[0]
    assert "Traceback" not in proc.stderr and proc.stdout == ""


def test_tau_max_is_one_bound_or_one_per_joint(tmp_path):
    per_joint = tmp_path / "per_joint.toml"
    per_joint.write_text("tau_max = [0.4, 0.2]\n")
    sc = load_scenario(str(per_joint))
    layout = [("tau_max", 2)]
    assert list(sc.ctrl_vector(layout, 2)) == [0.4, 0.2]
    assert list(load_scenario("test-a").ctrl_vector(layout, 2)) == [0.45, 0.45]
    for text, needle in (("tau_max = [0.4]\n", "list of 2 numbers"),
                         ("tau_max = [0.4, -1.0]\n", "> 0 for every joint")):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ScenarioError, match=needle):
            load_scenario(str(bad))


@pytest.mark.parametrize("path", ["/dev/null", "FOLDER", "EMPTY"])
def test_a_file_that_is_not_a_scenario_is_one_clear_error(tmp_path, path):
    if path == "FOLDER":
        path = str(tmp_path)
    elif path == "EMPTY":
        (tmp_path / "empty.toml").write_text("")
        path = str(tmp_path / "empty.toml")
    with pytest.raises(ScenarioError, match="not a scenario file|empty scenario file"):
        load_scenario(path)
