"""The ``itogen`` command line, run as a user runs it (subprocesses, exit codes, streams)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from itogen.runtime.capabilities import CAPABILITIES
from tests.helpers import robot_urdf, run_itogen, stderr_lines

ROOT = Path(__file__).resolve().parent.parent
SUBCOMMANDS = tuple(c.subcommand for c in CAPABILITIES)
SUMMARY_KEYS = {"scenario", "law", "seeds", "rms_position", "rms_position_after_1s",
                "rms_position_transient", "rms_position_steady", "rms_velocity",
                "rms_velocity_transient", "rms_velocity_steady", "rms_observer_position",
                "rms_observer_velocity", "chatter_torque", "chatter_gain", "max_abs_torque",
                "saturated_samples", "diverged", "diverged_runs", "scenario_data", "wall_time_s",
                "samples_per_s"}


def assert_user_error(proc, needle):
    """Exit 2, exactly one line on stderr naming the problem, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert needle in lines[0], lines[0]
    assert "Traceback" not in proc.stderr


# -- help and usage ----------------------------------------------------------------------------


@pytest.mark.skipif(shutil.which("itogen") is None, reason="itogen entry point not installed")
def test_entry_point_help(tmp_path):
    proc = subprocess.run(["itogen", "--help"], capture_output=True, text=True, cwd=tmp_path,
                          timeout=120)
    assert proc.returncode == 0 and "usage: itogen" in proc.stdout
    for command in SUBCOMMANDS:
        assert command in proc.stdout


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_subcommand_help(tmp_path, command):
    proc = run_itogen(command, "--help", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"usage: itogen {command}")


@pytest.mark.parametrize("args", [[], ["nope"], ["simulate"], ["derive"],
                                  ["simulate", "--scenario", "test-a", "--law", "pid"]],
                         ids=["none", "unknown", "missing_scenario", "missing_model", "law"])
def test_usage_errors_are_one_line(tmp_path, args):
    assert_user_error(run_itogen(*args, cwd=tmp_path), "itogen")


# -- derive ------------------------------------------------------------------------------------


def test_derive_prints_M_and_N(tmp_path):
    proc = run_itogen("derive", "--model", "phantom_omni", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "M(q) =" in out and "N(q, qdot) =" in out
    assert out.index("M(q) =") < out.index("N(q, qdot) =")
    # The corrected m11 (consistent with eqs. 4.6–4.7) carries α4 sin q3 + α5 cos q3; M22 = α6.
    assert "α₄⋅sin(q₃)" in out and "α₅⋅cos(q₃)" in out and "α₆" in out


def test_derive_latex(tmp_path):
    proc = run_itogen("derive", "--model", "phantom_omni", "--latex", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "\\begin{matrix}" in proc.stdout and "\\alpha_{6}" in proc.stdout
    assert "\\dot{q}_{1}" in proc.stdout and "⎡" not in proc.stdout


def test_derive_unknown_model(tmp_path):
    assert_user_error(run_itogen("derive", "--model", "nope", cwd=tmp_path), "'nope'")


def test_derive_missing_model_file(tmp_path):
    assert_user_error(run_itogen("derive", "--model-file", "missing.py", cwd=tmp_path),
                      "missing.py")


PENDULUM = """\
from itogen.symbolic.dynamics.lagrangian import RobotModel

def build():
    return RobotModel(name="pendulum", n=1, param_names=["l", "m"], param_nominal=[0.3, 0.5],
                      kinetic=lambda m, q, qd, th: 0.5 * th[1] * (th[0] * qd[0]) ** 2,
                      potential=lambda m, q, th: -th[1] * 9.81 * th[0] * m.cos(q[0]))
"""


def test_derive_header_of_a_model_without_description(tmp_path):
    (tmp_path / "pendulum.py").write_text(PENDULUM)
    proc = run_itogen("derive", "--model-file", "pendulum.py", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[0] == "# pendulum", proc.stdout.splitlines()[0]


#: Files that are not Python model files: (file name, content or None for a folder, words
#: the one-line refusal must hold).
NOT_MODEL_FILES = {
    "passwd": ("passwd", "root:x:0:0:root:/root:/bin/bash\n", ["not a Python file", ".py"]),
    "urdf": ("arm.urdf", "<robot name='a'/>\n", ["not a Python file", "--urdf"]),
    "folder": ("models", None, ["is a folder", ".py"]),
    "syntax_error": ("broken.py", "def build(:\n", ["not valid Python", "line 1"]),
    "binary": ("blob.py", b"\x7fELF\x00\x01\x02", ["not valid Python"]),
    "no_build": ("helpers.py", "X = 1\n", ["defines no build()", "RobotModel"]),
    "import_fails": ("deps.py", "\nimport no_such_module_xyz\n",
                     ["failed to import at line 2", "no_such_module_xyz"]),
}


@pytest.mark.parametrize("command", ["derive", "generate"])
@pytest.mark.parametrize("case", NOT_MODEL_FILES)
def test_not_a_model_file_is_one_line(tmp_path, command, case):
    name, content, needles = NOT_MODEL_FILES[case]
    path = tmp_path / name
    if content is None:
        path.mkdir()
    elif isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    proc = run_itogen(command, "--model-file", name, "--out", tmp_path / "gen", cwd=tmp_path) \
        if command == "generate" else run_itogen(command, "--model-file", name, cwd=tmp_path)
    for needle in [name, *needles]:
        assert_user_error(proc, needle)
    assert not (tmp_path / "gen").exists()


@pytest.mark.skipif(not Path("/dev/null").exists(), reason="no /dev/null")
def test_device_as_model_file(tmp_path):
    assert_user_error(run_itogen("derive", "--model-file", "/dev/null", cwd=tmp_path),
                      "not a regular file")


# -- generate ----------------------------------------------------------------------------------


def test_generate_check_outside_a_project_root(tmp_path):
    """Not a list of ~60 'missing' files: one line saying there is no generated/ and the fix."""
    proc = run_itogen("generate", "--check", cwd=tmp_path)
    assert_user_error(proc, "no generated/ folder")
    assert str(tmp_path) in proc.stderr and "--out" in proc.stderr
    assert "missing" not in proc.stdout + proc.stderr


def test_generate_check_out_missing_or_a_file(tmp_path):
    proc = run_itogen("generate", "--check", "--out", "nowhere", cwd=tmp_path)
    assert_user_error(proc, "--out nowhere: no such folder")
    assert "phantom_omni/" in proc.stderr
    (tmp_path / "afile").write_text("")
    assert_user_error(run_itogen("generate", "--check", "--out", "afile", cwd=tmp_path),
                      "is a file")
    assert not (tmp_path / "nowhere").exists()


def test_generate_check_of_a_model_never_generated_there(tmp_path):
    """The root exists but holds no pendulum/: one line for it, not a list of its files."""
    (tmp_path / "pendulum.py").write_text(PENDULUM)
    (tmp_path / "gen").mkdir()
    proc = run_itogen("generate", "--check", "--model-file", "pendulum.py", "--out", "gen",
                  cwd=tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "gen/pendulum: no such folder" in proc.stdout, proc.stdout
    assert "manifest.json" not in proc.stdout
    assert "itogen generate --out gen --model-file pendulum.py" in proc.stderr


def test_os_errors_name_the_path_not_the_errno(tmp_path):
    (tmp_path / "afile").write_text("")
    proc = run_itogen("generate", "--model", "planar_arm_2", "--out", "afile", cwd=tmp_path)
    assert_user_error(proc, "afile/planar_arm_2: a file is in the way")
    assert "Errno" not in proc.stderr



def test_generate_check_passes_on_committed_tree():
    proc = run_itogen("generate", "--check", cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_generate_check_names_changed_file_and_fix(tmp_path):
    out = tmp_path / "gen"
    proc = run_itogen("generate", "--model", "phantom_omni", "--out", out, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    folder = out / "phantom_omni"
    assert (folder / "manifest.json").is_file()
    assert run_itogen("generate", "--model", "phantom_omni", "--out", out, "--check",
                  cwd=tmp_path).returncode == 0
    with (folder / "observer.c").open("a") as f:
        f.write("/* edited by hand */\n")
    proc = run_itogen("generate", "--model", "phantom_omni", "--out", out, "--check", cwd=tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "observer.c" in proc.stdout + proc.stderr
    assert f"itogen generate --out {out} --model phantom_omni" in proc.stderr
    assert "Traceback" not in proc.stderr


# -- check, simulate, reproduce ---------------------------------------------------------------


@pytest.mark.slow
def test_check_json_every_check_passes(tmp_path):
    """~80 s: runs every machine-checkable claim (sympy, finite differences, IPOPT, ...)."""
    proc = run_itogen("check", "--json", cwd=tmp_path, timeout=1200)
    report = json.loads(proc.stdout)
    assert set(report) == {"checks"} and report["checks"]
    for check in report["checks"]:
        assert set(check) == {"name", "passed", "value", "tolerance", "detail", "seconds"}, check
    failed = [c for c in report["checks"] if not c["passed"]]
    assert not failed, failed
    assert proc.returncode == 0


def test_simulate_json_has_the_schema(tmp_path):
    proc = run_itogen("simulate", "--scenario", "test-a", "--law", "fixed", "--seeds", 2, "--json",
                  cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert set(summary) == SUMMARY_KEYS
    assert (summary["scenario"], summary["law"], summary["seeds"]) == ("test-a", "fixed", 2)
    assert summary["diverged"] == 0
    assert summary["diverged_runs"] == []
    assert summary["scenario_data"]["name"] == "test-a" and summary["scenario_data"]["dt"] == 1e-3
    for key in SUMMARY_KEYS - {"scenario", "law", "seeds", "max_abs_torque", "saturated_samples",
                               "diverged", "diverged_runs", "scenario_data", "wall_time_s",
                               "samples_per_s", "chatter_gain"}:
        assert set(summary[key]) == {"mean", "std"} and len(summary[key]["mean"]) == 2, key
    assert len(summary["max_abs_torque"]) == 2


def test_simulate_human_summary(tmp_path):
    proc = run_itogen("simulate", "--scenario", "test-b", "--law", "lyapunov", "--seeds", 1,
                  cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("test-b / lyapunov: 1 seeds, 0 diverged")
    assert "RMS position error [rad]" in proc.stdout


def test_simulate_reports_each_diverged_seed_in_one_line(tmp_path):
    """Torque noise whose covariance overflows: the estimate's covariance is not finite after
    the first sample. Exit 0 (a diverged run is a result), one stderr line per seed, the JSON
    says it."""
    scenario = tmp_path / "overshoot.toml"
    scenario.write_text("duration = 2.5\nsigma_w = 1e200\n")
    args = ("simulate", "--scenario", scenario, "--law", "lyapunov", "--seeds", 3,
            "--executor", "serial")
    proc = run_itogen(*args, "--json", cwd=tmp_path)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert stderr_lines(proc.stderr) == [
        f"itogen: seed {seed} diverged at t = 0 s (sample 0): covariance or observer state "
        "not finite" for seed in range(3)]
    summary = json.loads(proc.stdout)
    assert summary["diverged"] == 3 and summary["scenario_data"]["sigma_w"] == 1e200
    assert summary["diverged_runs"] == [{"seed": seed, "sample": 0, "t": 0.0,
                                         "cause": "covariance or observer state"}
                                        for seed in range(3)]
    human = run_itogen(*args, cwd=tmp_path)
    assert human.stdout.startswith("overshoot / lyapunov: 3 seeds, 3 diverged")
    assert "diverged: seeds 0, 1, 2, first at t = 0 s" in human.stdout


@pytest.mark.parametrize(("quick", "groups"), [(True, ()),
                                               (False, ("sensitivity", "sensitivity_adjoint"))])
def test_only_a_full_reproduce_compiles_chapter_5_ahead(tmp_path, monkeypatch, quick, groups):
    """A quick run skips Chapter 5 (its report says so, to save that compile): it must not
    compile Chapter 5's library in the background either. The full run does, ahead of use."""
    import itogen.runtime.core.loader
    import itogen.runtime.core.plots
    import itogen.runtime.report.reproduce as reproduce

    asked = []
    monkeypatch.setattr(reproduce, "steps", list)       # no step runs: only what is set up
    monkeypatch.setattr(itogen.runtime.core.loader, "prefetch",
                        lambda model, extra=(): asked.append((model, tuple(extra))))
    monkeypatch.setattr(itogen.runtime.core.plots, "Background",
                        type("Idle", (), {"submit": lambda self, *a: None}))
    reproduce.reproduce(tmp_path, quick=quick, progress=False)
    assert asked == [("phantom_omni", groups)]


@pytest.mark.slow
def test_reproduce_quick_writes_report(tmp_path, monkeypatch):
    """~160 s on 2 cores (it runs every check and both Chapter 4 scenarios). From a cold cache
    of its own: a quick run skips Chapter 5, so it compiles none of Chapter 5's library."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("ITOGEN_CACHE_DIR", str(cache))
    out = tmp_path / "results"
    proc = run_itogen("reproduce", "--quick", "--out", out, cwd=tmp_path, timeout=1800)
    assert proc.returncode == 0, proc.stderr
    compiled = sorted(p.name for p in cache.rglob("*.so"))
    assert "libphantom_omni.so" in compiled, compiled
    assert not [name for name in compiled if "sensitivity" in name], compiled
    report = (out / "report.md").read_text()
    assert "Table 4.4" in report and "m11" in report
    assert report.index("## Summary") < report.index("## Derived equations")
    assert "## Thesis results, one by one" in report and "**missing**" not in report
    # its log is lines a reader can read: no numpy warnings (a quick run's gains have no late
    # window), no redrawn bars
    assert "Warning" not in proc.stderr and "\r" not in proc.stderr, proc.stderr[-2000:]


# -- what a new user trips on ------------------------------------------------------------------


@pytest.mark.parametrize(("args", "needles"), [
    (["simulate", "--scenario", "ch6"], ["'ch6' is a master–slave scenario", "itogen estimate",
                                         "simulate-slave", "test-a, test-b"]),
    (["estimate", "--scenario", "test-b"], ["'test-b' is a closed-loop scenario",
                                            "itogen simulate", "ch6, ch6-thesis-noise"]),
], ids=["ch6_to_simulate", "test_b_to_estimate"])
def test_a_scenario_of_the_other_kind_says_which_command_takes_it(tmp_path, args, needles):
    proc = run_itogen(*args, cwd=tmp_path)
    assert_user_error(proc, needles[0])
    for needle in needles[1:]:
        assert needle in proc.stderr, proc.stderr
    assert "unknown scenario" not in proc.stderr


def test_sensitivity_help_lists_only_what_it_accepts(tmp_path):
    """It runs two campaigns, so it has no --checkpoint or --resume; its text shows '+10 %'."""
    text = run_itogen("sensitivity", "--help", cwd=tmp_path).stdout
    assert "--checkpoint" not in text and "--resume" not in text, text
    assert "%%" not in text and "+10 %" in " ".join(text.split()), text
    assert "--executor" in text                     # the campaign's other options stay


# -- derive of a URDF --------------------------------------------------------------------------


def test_derive_urdf_prints_floats_at_six_digits(tmp_path):
    """It printed 60-digit fractions; a URDF's M and N now print at its inertial values with
    6 significant digits, and say so."""
    proc = run_itogen("derive", "--urdf", robot_urdf("double_pendulum"), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "6 significant digits" in out.splitlines()[1], out
    assert not re.search(r"[1-9]\d{7,}", out), re.search(r"[1-9]\d{7,}", out)  # ≤ 7 digits
    assert "sin(q_joint2)" in out or "cos(q_joint2)" in out, out
    assert len(out) < 5000, len(out)


def test_derive_urdf_beyond_three_joints_prints_one_state_and_the_wait(tmp_path):
    """UR5 ran over 300 s with no output. Beyond 3 joints derive prints M and N at the middle
    of the joint limits (the model's own numbers) and says how long the symbolic form would
    take and how to ask for it."""
    import numpy as np

    from itogen.symbolic.codegen.workspace import Workspace
    from itogen.symbolic.dynamics.models import from_urdf

    proc = run_itogen("derive", "--urdf", robot_urdf("ur5_robot"), cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    note = [line for line in proc.stderr.splitlines() if line.startswith("itogen: note:")]
    assert len(note) == 1 and "--symbolic" in note[0] and "would take roughly" in note[0], note
    block = proc.stdout.split("M(q0) =\n", 1)[1].split("N(q0", 1)[0]
    printed = np.array([float(x) for x in re.findall(r"-?\d+\.?\d*(?:e[-+]?\d+)?", block)])
    model = from_urdf(robot_urdf("ur5_robot"))
    q0 = np.where(np.isfinite(model.q_lower + model.q_upper),
                  (model.q_lower + model.q_upper) / 2, 0.0)
    M = np.array(Workspace(model).function("M")(q0, model.param_nominal))
    np.testing.assert_allclose(printed.reshape(6, 6), M, rtol=1e-5, atol=1e-6 * abs(M).max())


def test_progress_in_a_log_is_plain_lines(tmp_path):
    """stderr captured (a log, CI): the progress of a long command is a few plain lines, not
    tqdm's redraws and cursor moves (reproduce filled its log with escape codes). The
    Phantom: the planar arm's generate can end within the bar's first second, and print
    nothing."""
    proc = run_itogen("generate", "--model", "phantom_omni", "--out", tmp_path / "g",
                      cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "\r" not in proc.stderr and "\x1b" not in proc.stderr, proc.stderr[:300]
    lines = proc.stderr.splitlines()
    assert lines and all(line.startswith("generating phantom_omni: ") for line in lines), lines
    assert lines[-1].startswith("generating phantom_omni: 100% ")
