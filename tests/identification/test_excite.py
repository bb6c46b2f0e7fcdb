"""``itogen excite`` as a user runs it (in-process, on the double pendulum): the 1 kHz record's
columns, that q̇ and q̈ are q's derivatives, rest at both ends, the limits less the margins at
every sample, a condition number below the random multisine's (and below the D-optimal
design's), the summary's keys, and bad input refused in one line with nothing written; on the
arms (UR5 here, UR5 and panda at the defaults in the slow run), the same at a record's end."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math

import numpy as np
import pytest

from itogen.runtime.cli import main
from itogen.runtime.identification import excite as excite_module
from itogen.runtime.identification.model import identification_model
from itogen.symbolic.identification import excitation
from tests.helpers import robot_urdf

PENDULUM = robot_urdf("double_pendulum")
#: The pendulum's joints (continuous in the packaged file) given a range, a speed and an effort
#: limit, so that every kind of limit binds.
LIMIT = '<limit lower="{lower}" upper="{upper}" effort="{effort}" velocity="4.0" />'
SECONDS, HARMONICS, MARGIN = 4.0, 4, 0.1
KEYS = {"urdf", "joints", "seconds", "period", "periods", "harmonics", "samples", "margin",
        "seed", "criterion", "q0", "base_parameters", "coefficients", "condition_number",
        "condition_number_random", "condition_number_random_within_limits",
        "condition_number_ratio", "log_det_information", "log_det_information_random",
        "log_det_scaled_information", "log_det_scaled_information_random", "limits_use",
        "limits_use_random", "limits_use_per_joint", "limits_allowed", "ipopt", "notes",
        "time_taken_s"}


def run_excite(*args) -> tuple[int, str, str]:
    """``itogen excite ARGS`` in this process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(["excite", *map(str, args)])
        except SystemExit as exc:                 # argparse's usage errors
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def limited_urdf(folder, lower=-1.5, upper=1.5, effort=1.0):
    """The pendulum with both joints limited (revolute, ±1.5 rad, 4 rad/s, 1 N·m)."""
    text = PENDULUM.read_text().replace(
        '<limit lower="0" upper="0" effort="0" velocity="0" />',
        LIMIT.format(lower=lower, upper=upper, effort=effort))
    path = folder / f"limited_{lower}_{upper}_{effort}.urdf"
    path.write_text(text)
    return path


def read_record(path):
    with open(path) as f:
        header = next(csv.reader(f))
    return header, np.loadtxt(path, delimiter=",", skiprows=1)


def design(folder, urdf, *args):
    """``itogen excite`` of ``urdf`` into folder/out: (summary, header, rows, model, out)."""
    code, out, err = run_excite("--urdf", urdf, *args, "--out", folder / "out", "--json")
    assert code == 0, err
    assert [line.split()[0] for line in err.splitlines()] == ["wrote"] * 3, err
    header, rows = read_record(folder / "out" / "excite.csv")
    return json.loads(out), header, rows, identification_model(urdf), folder / "out"


@pytest.fixture(scope="module")
def limited(tmp_path_factory):
    """The limited pendulum's design: (summary, header, rows, its model, the out folder)."""
    folder = tmp_path_factory.mktemp("excite")
    return design(folder, limited_urdf(folder), "--seconds", SECONDS, "--harmonics",
                  HARMONICS, "--margin", MARGIN)


def check_record(summary, rows, model, margin):
    """Rest at both ends, and positions, speeds and the model's torques W p⁰ within the limits
    less the margins at each 1 kHz row, as the summary's use of them says."""
    n = model.n
    q, qd, qdd = rows[:, 1:1 + n], rows[:, 1 + n:1 + 2 * n], rows[:, 1 + 2 * n:]
    for row in (rows[0], rows[-1]):
        assert np.max(np.abs(row[1 + n:])) < 1e-9, row
    lo, hi = np.array(model.limits.lower), np.array(model.limits.upper)
    span = hi - lo
    assert np.all(q >= lo + margin * span - 1e-12) and np.all(q <= hi - margin * span + 1e-12)
    for values, limit in ((qd, model.limits.velocity), (model.torque(q, qd, qdd),
                                                        model.limits.effort)):
        for j, lim in enumerate(limit):
            assert lim is None or np.max(np.abs(values[:, j])) <= (1 - margin) * lim + 1e-12
    used = summary["limits_use"]
    assert used["position"] <= 1 - 2 * margin + 1e-9
    assert all(used[k] is None or used[k] <= 1 - margin + 1e-9 for k in ("velocity", "effort"))


def test_the_record_has_its_columns_at_1_khz(limited):
    summary, header, rows, _, out = limited
    assert header == ["t", "q_1", "q_2", "qd_1", "qd_2", "qdd_1", "qdd_2"]
    assert rows.shape == (round(1000 * SECONDS) + 1, 7)
    np.testing.assert_allclose(rows[:, 0], np.arange(rows.shape[0]) / 1000, atol=1e-15)
    assert sorted(p.name for p in out.iterdir()) == ["excite.csv", "excite.json", "excite.png"]
    assert json.loads((out / "excite.json").read_text()) == summary


def test_velocity_and_acceleration_are_the_derivatives_of_the_position(limited):
    """Central differences of the CSV's q and q̇ (error h²/6 · max|q'''|, ~1e-6 here)."""
    _, _, rows, _, _ = limited
    h = 1e-3
    q, qd, qdd = rows[:, 1:3], rows[:, 3:5], rows[:, 5:7]
    for f, df in ((q, qd), (qd, qdd)):
        central = (f[2:] - f[:-2]) / (2 * h)
        assert np.max(np.abs(central - df[1:-1])) <= 1e-4 * np.max(np.abs(df))


def test_the_record_starts_and_ends_at_rest(limited):
    summary, _, rows, model, _ = limited
    assert rows[-1, 0] == SECONDS
    check_record(summary, rows, model, MARGIN)


def test_the_limits_less_the_margins_hold_at_every_sample(limited):
    """Positions, speeds and the model's torques W p⁰ at each 1 kHz row, and the summary's
    use of them (what the margins allow: 1 − 2m of the half-range, 1 − m of the others)."""
    summary, _, rows, model, _ = limited
    lo, hi = np.array(model.limits.lower), np.array(model.limits.upper)
    q, qd, qdd = rows[:, 1:3], rows[:, 3:5], rows[:, 5:7]
    span = hi - lo
    assert np.all(q >= lo + MARGIN * span - 1e-12) and np.all(q <= hi - MARGIN * span + 1e-12)
    assert np.all(np.abs(qd) <= (1 - MARGIN) * np.array(model.limits.velocity) + 1e-12)
    tau = model.torque(q, qd, qdd)
    assert np.all(np.abs(tau) <= (1 - MARGIN) * np.array(model.limits.effort) + 1e-12)
    used = summary["limits_use"]
    assert used["position"] <= 1 - 2 * MARGIN + 1e-9
    assert used["velocity"] <= 1 - MARGIN + 1e-9 and used["effort"] <= 1 - MARGIN + 1e-9
    np.testing.assert_allclose(used["effort"], np.max(np.abs(tau) / model.limits.effort),
                               rtol=1e-9)
    assert used["velocity"] > 0.5                  # the design uses what it is given


def test_the_design_is_better_conditioned_than_a_random_multisine(limited):
    summary = limited[0]
    assert summary["criterion"] == "scaled-d"
    assert summary["condition_number"] < summary["condition_number_random"]
    assert summary["condition_number"] < summary["condition_number_random_within_limits"]
    assert summary["log_det_scaled_information"] > summary["log_det_scaled_information_random"]
    assert summary["log_det_scaled_information"] < 0          # 0 only for orthogonal columns
    assert summary["ipopt"]["iterations"] > 0


def test_the_scaled_criterion_is_better_conditioned_than_the_d_optimal_one(limited, tmp_path):
    """--criterion d maximises log det of the information itself: more of it, a larger
    condition number than the default's, within the same limits."""
    summary = limited[0]
    d, _, rows, model, _ = design(tmp_path, summary["urdf"], "--seconds", SECONDS,
                                  "--harmonics", HARMONICS, "--margin", MARGIN,
                                  "--criterion", "d")
    assert d["criterion"] == "d"
    check_record(d, rows, model, MARGIN)
    assert summary["condition_number"] < d["condition_number"]
    assert d["log_det_information"] > summary["log_det_information"]
    assert excite_module.CRITERIA == excitation.CRITERIA


@pytest.fixture(scope="module")
def ur5(tmp_path_factory):
    """UR5's design over a short record, few harmonics and samples (its limits all bind)."""
    folder = tmp_path_factory.mktemp("excite_ur5")
    return design(folder, robot_urdf("ur5_robot"), "--seconds", 4, "--harmonics", 3,
                  "--samples", 16, "--max-iter", 100)


def test_on_an_arm_the_design_keeps_its_limits_and_beats_the_multisine(ur5):
    summary, _, rows, model, _ = ur5
    assert summary["base_parameters"] == model.base.count and rows.shape[1] == 1 + 3 * model.n
    check_record(summary, rows, model, excite_module.MARGIN)
    assert summary["condition_number"] < summary["condition_number_random"]
    assert summary["condition_number"] < summary["condition_number_random_within_limits"]


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["ur5_robot", "panda_arm"])
def test_at_the_defaults_the_arms_design_beats_the_multisine(robot, tmp_path):
    """10 s at the defaults (docs/identification.md's table): within the limits, at rest at
    both ends, better conditioned than the multisine of the same amplitude and than it scaled
    within the limits."""
    summary, _, rows, model, _ = design(tmp_path, robot_urdf(robot), "--seconds", 10)
    check_record(summary, rows, model, excite_module.MARGIN)
    assert summary["condition_number_ratio"] < 1
    assert summary["condition_number"] < summary["condition_number_random_within_limits"]


def test_the_summary_has_its_keys(limited):
    summary = limited[0]
    assert KEYS <= set(summary), KEYS - set(summary)
    assert summary["base_parameters"] == 12
    a, b = (np.array(summary["coefficients"][k]) for k in "ab")
    assert a.shape == b.shape == (2, HARMONICS)
    # the coefficients are the record's: at rest (Σ_l a_l = Σ_l l b_l = 0), q(0) from b
    np.testing.assert_allclose(a.sum(axis=1), 0, atol=1e-12)
    np.testing.assert_allclose(b @ np.arange(1, HARMONICS + 1), 0, atol=1e-12)
    w = 2 * math.pi / summary["period"]
    q_start = np.array(summary["q0"]) + b @ (1 / (w * np.arange(1, HARMONICS + 1)))
    np.testing.assert_allclose(q_start, limited[2][0, 1:3], atol=1e-12)


def test_the_torque_of_the_nlp_is_the_model_s(tmp_path):
    """The RNEA torque the effort limits use is W p⁰, also with a locked joint."""
    for urdf, lock in ((PENDULUM, None), (robot_urdf("panda_arm"), {"panda_joint7": 0.5})):
        model = identification_model(urdf, lock=lock)
        rng = np.random.default_rng(0)
        q, qd, qdd = (rng.uniform(-2, 2, (20, model.n)) for _ in range(3))
        tau = np.array(excite_module.torque_function(model).map(20)(q.T, qd.T, qdd.T)).T
        expected = model.torque(q, qd, qdd)
        assert np.max(np.abs(tau - expected)) <= 1e-12 * max(1.0, np.max(np.abs(expected)))


def test_a_record_of_part_periods_is_rounded_up_to_end_at_rest(tmp_path):
    """2.5 s of 1 s periods: 3 s, said so; the packaged pendulum's continuous joints: ±π."""
    code, out, err = run_excite("--urdf", "double_pendulum", "--seconds", 2.5, "--period", 1,
                                "--harmonics", 2, "--out", tmp_path, "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert (summary["seconds"], summary["period"], summary["periods"]) == (3.0, 1.0, 3)
    notes = " ".join(summary["notes"])
    assert "the record is 3 s, not 2.5 s" in notes and "[-π, π]" in notes
    _, rows = read_record(tmp_path / "excite.csv")
    assert rows.shape[0] == 3001 and np.max(np.abs(rows[[0, 1000, 2000, 3000], 3:])) < 1e-9
    np.testing.assert_allclose(rows[1000, 1:], rows[0, 1:], atol=1e-12)   # periodic


def test_timing_rounds_to_whole_periods_and_milliseconds():
    assert excite_module.timing(5.0, None) == (5000, 5000, [])
    assert excite_module.timing(20.0, None) == (10000, 20000, [])   # 10 s periods, repeated
    period, total, notes = excite_module.timing(25.0, None)
    assert (period, total) == (8334, 25002) and len(notes) == 1
    period, total, notes = excite_module.timing(3.0, 1.0005)
    assert (period, total) == (1000, 3000) and "rounded to 1 s" in notes[0]


BAD = [
    (("--seconds", 0), "--seconds"),
    (("--seconds", -1), "--seconds"),
    (("--seconds", "nan"), "--seconds"),
    (("--seconds", "inf"), "--seconds"),
    (("--seconds", 3, "--harmonics", 0), "--harmonics"),
    (("--seconds", 3, "--period", 0), "--period"),
    (("--seconds", 3, "--period", 4), "--period"),
    (("--seconds", 3, "--margin", 0.5), "--margin"),
    (("--seconds", 3, "--margin", -0.1), "--margin"),
    (("--seconds", 3, "--samples", 5), "--samples"),
    (("--seconds", 3, "--seed", -1), "--seed"),
    (("--seconds", "three"), "--seconds"),
    ((), "--seconds"),
]


@pytest.mark.parametrize("args, flag", BAD, ids=[" ".join(map(str, a)) or "none"
                                                 for a, _ in BAD])
def test_bad_input_is_refused_in_one_line_and_writes_nothing(tmp_path, args, flag):
    out = tmp_path / "out"
    out.mkdir()
    code, stdout, err = run_excite("--urdf", "double_pendulum", *args, "--out", out)
    assert code == 2, (stdout, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0] and flag in lines[0], err
    assert list(out.iterdir()) == []


def test_a_robot_that_cannot_hold_itself_within_its_efforts_is_refused(tmp_path):
    """The middle of [0.5, 1.5] rad is 1 rad from upright: gravity needs more than 0.05 N·m."""
    urdf = limited_urdf(tmp_path, lower=0.5, upper=1.5, effort=0.05)
    code, _, err = run_excite("--urdf", urdf, "--seconds", 2, "--harmonics", 2,
                              "--out", tmp_path / "out")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "effort" in err, err
    assert not (tmp_path / "out").exists()


def test_a_failure_while_writing_leaves_nothing(tmp_path, monkeypatch):
    def broken(path, *args):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(excite_module, "write_png", broken)
    out = tmp_path / "out"
    code, _, err = run_excite("--urdf", "double_pendulum", "--seconds", 1, "--harmonics", 2,
                              "--out", out)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def failing_ipopt(monkeypatch, status: str) -> None:
    """ca.nlpsol replaced by IPOPT that solves as usual but reports ``status`` and no success."""
    import casadi as ca

    nlpsol = ca.nlpsol

    class Failing:
        def __init__(self, *args, **kwargs):
            self.solver = nlpsol(*args, **kwargs)

        def __call__(self, **kwargs):
            return self.solver(**kwargs)

        def stats(self):
            return {**self.solver.stats(), "success": False, "return_status": status}

    monkeypatch.setattr(ca, "nlpsol", Failing)


def test_an_ipopt_failure_is_refused_in_one_line_naming_it(tmp_path, monkeypatch):
    failing_ipopt(monkeypatch, "Infeasible_Problem_Detected")
    code, _, err = run_excite("--urdf", "double_pendulum", "--seconds", 1, "--harmonics", 2,
                              "--max-iter", 3, "--out", tmp_path / "out")
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "IPOPT" in err and "Infeasible_Problem_Detected" in err, err
    assert not (tmp_path / "out").exists()


def test_a_failed_step_keeps_ipopt_s_last_iterate_within_the_limits(tmp_path, monkeypatch):
    """Error_In_Step_Computation (L-BFGS's step, now and then): the last iterate is the design,
    checked against the limits as any, and the summary says the status."""
    failing_ipopt(monkeypatch, "Error_In_Step_Computation")
    summary, _, rows, model, _ = design(tmp_path, limited_urdf(tmp_path), "--seconds", 1,
                                        "--harmonics", 2, "--max-iter", 20)
    assert summary["ipopt"]["status"] == "Error_In_Step_Computation"
    assert not summary["ipopt"]["success"]
    check_record(summary, rows, model, excite_module.MARGIN)
