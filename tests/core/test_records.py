"""Recorded master–slave data in and out of ``itogen estimate`` (docs/estimation.md), run as a
user runs it: files written by another program, NPZ, the simulate-slave round trip, every kind
of bad data refused in one line with exit 2, and the ``--json`` schema.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

import itogen
from itogen.runtime.core.records import read_record, simulate_record
from itogen.runtime.core.scenario import load_scenario
from itogen.runtime.estimation.estimate import estimate
from tests.helpers import run_itogen

#: Full gains with off-diagonals (acceleration units), joint 3 damped enough to be stable.
KP = [[1.69, 0.2], [0.1, 0.6]]
KD = [[0.3, 0.05], [0.0, 0.2]]
JSON_KEYS = {"method", "samples", "dt", "Kp", "Kd", "crlb_std", "sigma_e", "sigma_e_estimated",
             "force", "truth", "monte_carlo"}


def run_json(*args, cwd) -> dict:
    proc = run_itogen(*args, "--json", cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def assert_refused(proc, *needles):
    """Exit 2, exactly one line on stderr, no traceback, naming the problem."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


@pytest.fixture(scope="module")
def gen():
    """Loaded (and compiled into the session cache) before any subprocess needs it."""
    return itogen.load("phantom_omni")


@pytest.fixture(scope="module")
def full_gains(gen, tmp_path_factory):
    """A 20 s record simulated from a user's scenario file with full 2 × 2 gains."""
    path = tmp_path_factory.mktemp("scenario") / "full_gains.toml"
    path.write_text(f"samples = 20000\n\n[gains]\nKp = {KP}\nKd = {KD}\n")
    sc = load_scenario(str(path), kind="ch6")
    assert sc.data["gains"] == {"Kp": KP, "Kd": KD}
    return simulate_record(gen, sc, seed=11)


def header(n):
    return (["t"] + [f"qm_{j + 1}" for j in range(n)] + [f"qs_{j + 1}" for j in range(n)]
            + [f"tau_{j + 1}" for j in range(n)])


def write_foreign_csv(path, record, fmt="%.10f"):
    """The CSV another program would write: csv module (CRLF line ends), fixed-point floats."""
    t = np.arange(record.samples) * record.dt
    rows = np.vstack([t, record.qm, record.qs, record.tau]).T
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header(record.n))
        writer.writerows([[fmt % v for v in row] for row in rows])
    return path


def assert_within_crlb(result, Kp, Kd, k=4.0):
    for key, true in (("Kp", Kp), ("Kd", Kd)):
        est, std = np.array(result[key]), np.array(result["crlb_std"][key])
        assert np.all(np.abs(est - np.array(true)) <= k * std), (key, est, std)


# -- good data ----------------------------------------------------------------------------------


def test_foreign_csv_with_full_gains_is_estimated(gen, full_gains, tmp_path):
    """Every entry, off-diagonals included, within 4 CRLB std of the truth; and the same
    estimate as from the record in memory (the file is read column by column as documented).

    The second check carries the weight for the joint-3 stiffness entries, whose CRLB std on
    20 s is ~1 (their information is swamped by the Phantom's gravity stiffness ≈ 83 s⁻²)."""
    path = write_foreign_csv(tmp_path / "recorded.csv", full_gains)
    result = run_json("estimate", "--data", path, cwd=tmp_path)
    assert result["samples"] == full_gains.samples
    assert result["dt"] == pytest.approx(full_gains.dt, rel=1e-9)
    assert result["truth"] is None and result["force"] is None     # nothing to compare with
    assert_within_crlb(result, KP, KD)
    direct = estimate(gen, full_gains, method="ls")
    std_p, std_d = direct.crlb_std()
    # "%.10f" rounds q to 5e-11 rad; the noise moves q by ~1e-6 a sample: ≪ 1 % of a std.
    assert np.all(np.abs(np.array(result["Kp"]) - direct.Kp) <= 0.01 * std_p)
    assert np.all(np.abs(np.array(result["Kd"]) - direct.Kd) <= 0.01 * std_d)


def test_npz_input(gen, full_gains, tmp_path):
    path = tmp_path / "recorded.npz"
    np.savez(path, t=np.arange(full_gains.samples) * full_gains.dt, qm=full_gains.qm.T,
             qs=full_gains.qs.T, tau=full_gains.tau.T)
    result = run_json("estimate", "--data", path, cwd=tmp_path)
    direct = estimate(gen, full_gains, method="ls")
    np.testing.assert_allclose(result["Kp"], direct.Kp, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(result["Kd"], direct.Kd, rtol=1e-9, atol=1e-12)
    assert_within_crlb(result, KP, KD)


def test_simulate_slave_then_estimate_round_trips(tmp_path):
    """``simulate-slave`` writes what ``estimate --data`` reads: the same estimate as
    ``estimate --scenario`` on the same simulated record (seed 0)."""
    proc = run_itogen("simulate-slave", "--scenario", "ch6", "--samples", 5000, "--out", "f.csv",
                  cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    lines = (tmp_path / "f.csv").read_text().splitlines()
    assert lines[0] == ",".join(header(2)) and len(lines) == 5001
    from_file = run_json("estimate", "--data", "f.csv", cwd=tmp_path)
    simulated = run_json("estimate", "--scenario", "ch6", "--samples", 5000, cwd=tmp_path)
    assert from_file["samples"] == simulated["samples"] == 5000
    for key in ("Kp", "Kd", "sigma_e"):
        np.testing.assert_allclose(from_file[key], simulated[key], rtol=1e-9)
    assert from_file["truth"] is None and simulated["truth"] is not None


# -- bad data -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small(gen):
    """A valid 300-sample record to break in each test."""
    return simulate_record(gen, load_scenario("ch6", kind="ch6"), samples=300, seed=2)


def csv_text(record, names=None, rows=None):
    names = names or header(record.n)
    data = np.vstack([np.arange(record.samples) * record.dt, record.qm, record.qs,
                      record.tau]).T if rows is None else rows
    body = "\n".join(",".join(v if isinstance(v, str) else repr(float(v)) for v in row)
                     for row in data)
    return ",".join(names) + "\n" + body + "\n"


def rows_of(record):
    data = np.vstack([np.arange(record.samples) * record.dt, record.qm, record.qs, record.tau]).T
    return [list(row) for row in data]


def estimate_file(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return run_itogen("estimate", "--data", path, cwd=tmp_path)


def test_refuses_missing_column(small, tmp_path):
    names = header(2)
    rows = [r[:-1] for r in rows_of(small)]
    proc = estimate_file(tmp_path, "r.csv", csv_text(small, names[:-1], rows))
    assert_refused(proc, "tau_2", "header")


def test_refuses_misnamed_column(small, tmp_path):
    names = ["t", "qm1", "qm2", "qs_1", "qs_2", "tau_1", "tau_2"]
    proc = estimate_file(tmp_path, "r.csv", csv_text(small, names))
    assert_refused(proc, "qm1", "qm_1")


def test_columns_are_found_by_name_in_any_order(small, tmp_path):
    """A file whose columns are all there in another order is read by name: the same record
    as the documented order (it used to say "missing or misnamed: qm_1" with qm_1 there)."""
    names = header(2)
    order = [0, 5, 1, 3, 6, 2, 4]                       # t, tau_1, qm_1, qs_1, tau_2, …
    rows = [[row[i] for i in order] for row in rows_of(small)]
    (tmp_path / "shuffled.csv").write_text(csv_text(small, [names[i] for i in order], rows))
    (tmp_path / "ordered.csv").write_text(csv_text(small))
    shuffled, ordered = (read_record(tmp_path / f"{name}.csv") for name in ("shuffled",
                                                                             "ordered"))
    for key in ("qm", "qs", "tau", "t"):
        np.testing.assert_array_equal(getattr(shuffled, key), getattr(ordered, key))


def test_refuses_a_column_given_twice(small, tmp_path):
    names = header(2)
    names[5] = "qm_1"                                   # tau_1 missing, qm_1 twice
    proc = estimate_file(tmp_path, "r.csv", csv_text(small, names))
    assert_refused(proc, "twice: qm_1", "missing or misnamed: tau_1")


@pytest.mark.parametrize("value", ["abc", "1.2.3", ""], ids=["word", "two_points", "blank"])
def test_refuses_non_numeric_value(small, tmp_path, value):
    rows = rows_of(small)
    rows[10][3] = value                     # data row 10 is line 12 of the file
    proc = estimate_file(tmp_path, "r.csv", csv_text(small, rows=rows))
    assert_refused(proc, "non-numeric", "row 12")


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_refuses_non_finite_value(small, tmp_path, value):
    rows = rows_of(small)
    rows[20][4] = value                     # qs_2 on line 22
    proc = estimate_file(tmp_path, "r.csv", csv_text(small, rows=rows))
    assert_refused(proc, "non-finite", "qs_2 (joint 2)", "row 22 (sample 20)")


def test_refuses_decreasing_time(small, tmp_path):
    rows = rows_of(small)
    rows[30][0] = rows[28][0]               # t on line 32 goes back
    proc = estimate_file(tmp_path, "r.csv", csv_text(small, rows=rows))
    assert_refused(proc, "does not increase")
    assert "row 31" in proc.stderr or "row 32" in proc.stderr, proc.stderr


def test_refuses_non_uniform_time(small, tmp_path):
    rows = rows_of(small)
    for row in rows[40:]:
        row[0] += 0.3 * small.dt            # one step of 1.3 Δ
    proc = estimate_file(tmp_path, "r.csv", csv_text(small, rows=rows))
    assert_refused(proc, "not uniform")


def test_refuses_ragged_row(small, tmp_path):
    rows = rows_of(small)
    rows[5] = rows[5][:4]
    proc = estimate_file(tmp_path, "r.csv", csv_text(small, rows=rows))
    assert_refused(proc, "row 7", "fields")


@pytest.mark.parametrize("samples", [2, 5])
def test_refuses_too_few_samples(small, tmp_path, samples):
    proc = estimate_file(tmp_path, "r.csv", csv_text(small, rows=rows_of(small)[:samples]))
    assert_refused(proc, f"{samples} samples")


def test_refuses_record_without_excitation(small, tmp_path):
    """q_s ≡ q_m: δq = 0, the information matrix is singular."""
    rows = rows_of(small)
    for row in rows:
        row[3:5] = row[1:3]
    proc = estimate_file(tmp_path, "r.csv", csv_text(small, rows=rows))
    assert_refused(proc, "condition number", "excitation")


def test_refuses_wrong_joint_count(small, tmp_path):
    names = ["t", "qm_1", "qm_2", "qm_3", "qs_1", "qs_2", "qs_3", "tau_1", "tau_2", "tau_3"]
    rows = [[r[0], r[1], r[2], 0.0, r[3], r[4], 0.0, r[5], r[6], 0.0] for r in rows_of(small)]
    proc = estimate_file(tmp_path, "r.csv", csv_text(small, names, rows))
    assert_refused(proc, "3 joints", "phantom_omni", "2")


def test_refuses_empty_file(tmp_path):
    assert_refused(estimate_file(tmp_path, "r.csv", ""), "empty", "t,qm_1..qm_n")


def test_refuses_header_without_rows(tmp_path):
    proc = estimate_file(tmp_path, "r.csv", ",".join(header(2)) + "\n")
    assert_refused(proc, "r.csv", "no data rows", "at least 3")


@pytest.mark.skipif(not Path("/dev/null").exists(), reason="no /dev/null")
def test_refuses_a_device(tmp_path):
    """It exists: say it is not a regular file, not that it does not exist."""
    proc = run_itogen("estimate", "--data", "/dev/null", cwd=tmp_path)
    assert_refused(proc, "/dev/null", "not a regular file", ".csv or .npz")
    assert "does not exist" not in proc.stderr


def test_refuses_a_folder(tmp_path):
    (tmp_path / "records").mkdir()
    assert_refused(run_itogen("estimate", "--data", "records", cwd=tmp_path), "is a folder")


@pytest.mark.parametrize(("content", "needles"), [
    (b"\x7fELF\x02\x01\x01\x00" + bytes(range(256)), ["not a text file", "NUL"]),
    ("t,qm_1,qs_1,tau_1\n0,1,2,\xe9\n".encode("latin-1"), ["not a text file", "0xe9"]),
    (b"\n\nt,qm_1,qs_1,tau_1\n", ["line 1 is blank", "t,qm_1..qm_n"]),
    (b"t;qm_1;qs_1;tau_1\n0;1;2;3\n", ["separated by ';'", "commas"]),
], ids=["binary", "latin1", "blank_first_line", "semicolons"])
def test_refuses_a_file_that_is_not_a_csv(tmp_path, content, needles):
    path = tmp_path / "r.csv"
    path.write_bytes(content)
    assert_refused(run_itogen("estimate", "--data", path, cwd=tmp_path), "r.csv", *needles)


def test_npz_named_csv_is_read_as_npz(small, tmp_path):
    """An .npz is recognised by its zip signature whatever its name."""
    path = tmp_path / "record.npz"
    np.savez(path, t=np.arange(small.samples) * small.dt, qm=small.qm.T, qs=small.qs.T,
             tau=small.tau.T)
    record = read_record(path.rename(tmp_path / "record.csv"))
    np.testing.assert_array_equal(record.qm, small.qm)
    np.testing.assert_array_equal(record.tau, small.tau)


def test_refuses_missing_file(tmp_path):
    assert_refused(run_itogen("estimate", "--data", tmp_path / "nope.csv", cwd=tmp_path),
                   "nope.csv", "does not exist")


def _npz_bytes(record, tmp_path):
    path = tmp_path / "good.npz"
    np.savez(path, t=np.arange(record.samples) * record.dt, qm=record.qm.T, qs=record.qs.T,
             tau=record.tau.T)
    return path.read_bytes()


@pytest.mark.parametrize("damage", ["not_a_zip", "truncated", "bad_crc"])
def test_refuses_corrupt_npz(gen, small, tmp_path, damage):
    data = bytearray(_npz_bytes(small, tmp_path))
    if damage == "not_a_zip":
        data = bytearray(b"this is not an archive\n" * 20)
    elif damage == "truncated":
        data = data[: len(data) // 2]
    else:                                  # flip bytes inside the first member's data
        data[200:260] = bytes(60)
    path = tmp_path / "bad.npz"
    path.write_bytes(bytes(data))
    assert_refused(run_itogen("estimate", "--data", path, cwd=tmp_path), "bad.npz")


def test_refuses_npz_without_an_array(small, tmp_path):
    path = tmp_path / "partial.npz"
    np.savez(path, t=np.arange(small.samples) * small.dt, qm=small.qm.T, qs=small.qs.T)
    assert_refused(run_itogen("estimate", "--data", path, cwd=tmp_path), "tau")


# -- the JSON document --------------------------------------------------------------------------


def _assert_matrix(value, n=2):
    assert isinstance(value, list) and len(value) == n
    assert all(isinstance(row, list) and len(row) == n
               and all(isinstance(v, float) for v in row) for row in value)


def test_json_schema(tmp_path):
    result = run_json("estimate", "--scenario", "ch6", cwd=tmp_path)
    assert set(result) == JSON_KEYS
    assert result["method"] == "ls" and result["samples"] == 20000
    assert result["dt"] == 1e-3
    for key in ("Kp", "Kd"):
        _assert_matrix(result[key])
    assert set(result["crlb_std"]) == {"Kp", "Kd"}
    _assert_matrix(result["crlb_std"]["Kp"])
    _assert_matrix(result["crlb_std"]["Kd"])
    assert isinstance(result["sigma_e"], float) and result["sigma_e_estimated"] is True
    assert set(result["force"]) == {"rms_error", "correlation"}
    assert isinstance(result["force"]["rms_error"], float)
    assert len(result["force"]["correlation"]) == 2
    assert set(result["truth"]) == {"Kp", "Kd"}
    assert result["truth"] == {"Kp": [[1.69, 0.0], [0.0, 0.6]], "Kd": [[0.3, 0.0], [0.0, 0.01]]}
    assert result["monte_carlo"] is None


def test_json_monte_carlo(tmp_path):
    result = run_json("estimate", "--scenario", "ch6", "--samples", 5000, "--trials", 3,
                      cwd=tmp_path)
    assert set(result) == JSON_KEYS
    mc = result["monte_carlo"]
    assert set(mc) == {"trials", "samples", "bias_over_crlb_std", "var_over_crlb", "var_ratio_std"}
    assert mc["trials"] == 3 and mc["samples"] == 5000
    for key in ("bias_over_crlb_std", "var_over_crlb"):
        assert len(mc[key]) == 8 and all(isinstance(v, float) for v in mc[key])
    assert all(v > 0 for v in mc["var_over_crlb"])


def test_records_of_one_scenario_share_the_master_but_not_its_arrays():
    """The master (q_m, τ_mo) is computed once per scenario and length; each record gets its
    own copy, so changing one record cannot change the next."""
    from itogen.runtime.core import records

    gen = itogen.load("phantom_omni")
    sc = load_scenario("ch6", kind="ch6")
    a = records.simulate_record(gen, sc, samples=500, seed=1)
    b = records.simulate_record(gen, sc, samples=500, seed=2)
    assert np.array_equal(a.qm, b.qm) and np.array_equal(a.tau, b.tau)
    assert not np.array_equal(a.qs, b.qs)
    a.qm[:] = 0.0
    c = records.simulate_record(gen, sc, samples=500, seed=1)
    assert np.array_equal(c.qm, b.qm) and np.array_equal(c.qs, records.simulate_record(
        gen, sc, samples=500, seed=1).qs)
