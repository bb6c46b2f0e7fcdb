"""``itogen estimate`` and ``simulate-slave`` as a new user calls them: what the text shows
(the Monte Carlo result, gains fixed by ``--structure diagonal``) and the values refused in
one line (σ_E ≤ 0, a record of 0 samples)."""

from __future__ import annotations

import json

import pytest

import itogen
from tests.core.test_records import assert_refused
from tests.helpers import run_itogen


@pytest.fixture(scope="module", autouse=True)
def compiled():
    """The Phantom's library compiled into the session cache before a subprocess needs it."""
    return itogen.load("phantom_omni")


def test_monte_carlo_is_printed_in_text_mode(tmp_path):
    """``--trials M`` without ``--json`` used to print no Monte Carlo result at all."""
    proc = run_itogen("estimate", "--scenario", "ch6", "--samples", 2000, "--trials", 3,
                  "--executor", "serial", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert "Monte Carlo over 3 records of 2000 samples" in text, text
    assert "Kp bias/std, var/CRLB =" in text and "Kd bias/std, var/CRLB =" in text, text
    as_json = json.loads(run_itogen("estimate", "--scenario", "ch6", "--samples", 2000, "--trials",
                                3, "--executor", "serial", "--json", cwd=tmp_path).stdout)
    first = as_json["monte_carlo"]["bias_over_crlb_std"][0]
    assert f"[{first:+.2f}, " in text            # the same numbers as the JSON's


@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf"])
def test_a_known_sigma_e_must_be_positive(tmp_path, value):
    """σ_E = −1 gave negative correlations, 0 gave CRLB ±0, RMS inf and numpy warnings."""
    proc = run_itogen("estimate", "--scenario", "ch6", "--samples", 2000, "--sigma-e", value,
                  cwd=tmp_path)
    assert_refused(proc, "--sigma-e must be a positive number")


@pytest.mark.parametrize("command", [
    ["estimate", "--scenario", "ch6"],
    ["simulate-slave", "--out", "r.csv"],
], ids=["estimate", "simulate-slave"])
@pytest.mark.parametrize("samples", ["0", "2", "-5"])
def test_samples_below_three_are_refused(tmp_path, command, samples):
    """``--samples 0`` was silently replaced by the scenario's 20000."""
    proc = run_itogen(*command, "--samples", samples, cwd=tmp_path)
    assert_refused(proc, "--samples must be at least 3", f"not {samples}")
    assert not (tmp_path / "r.csv").exists()


def test_diagonal_structure_prints_fixed_gains_as_fixed(tmp_path):
    """Off-diagonal gains that ``--structure diagonal`` holds at 0 have no CRLB: the text says
    "0 (fixed)" and the JSON's std is null, instead of "0 ± 0.28"; the free entries' std is the
    bound of the constrained problem."""
    args = ("estimate", "--scenario", "ch6", "--samples", 5000, "--method", "nlp",
            "--structure", "diagonal")
    proc = run_itogen(*args, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = [line for line in proc.stdout.splitlines() if line.startswith("  [")]
    assert len(rows) == 4, proc.stdout                # Kp and Kd, 2 rows each
    for i, row in enumerate(rows):
        cells = row.strip(" []").split(", ")
        assert cells[1 - i % 2] == "0 (fixed)" and "±" in cells[i % 2], row
    result = json.loads(run_itogen(*args, "--json", cwd=tmp_path).stdout)
    for key in ("Kp", "Kd"):
        std = result["crlb_std"][key]
        assert std[0][1] is None and std[1][0] is None, std
        assert std[0][0] > 0 and std[1][1] > 0, std
    full = json.loads(run_itogen("estimate", "--scenario", "ch6", "--samples", 5000, "--json",
                             cwd=tmp_path).stdout)
    # Fewer unknowns, less uncertainty: the constrained bound is at most the full one (per
    # unit σ̂_E, which each estimate takes from its own residual).
    for key in ("Kp", "Kd"):
        for j in range(2):
            assert (result["crlb_std"][key][j][j] / result["sigma_e"]
                    <= full["crlb_std"][key][j][j] / full["sigma_e"] * (1 + 1e-9))


def test_a_record_is_checked_before_the_robots_code_is_generated(tmp_path):
    """A new user gave ``estimate --urdf`` one arm's record (t, q_…, tau_…): it generated and
    compiled the robot's code for 28 s, then refused the header saying that t and tau_1 were
    "not a record's column" although it requires them. Now it refuses at once, generates
    nothing, names only what is really missing or extra, and points to ``itogen force``."""
    from tests.helpers import robot_urdf

    record = tmp_path / "rec.csv"
    record.write_text("t,q_1,q_2,tau_1,tau_2\n" + "".join(f"{k / 1000},0,0,0,0\n"
                                                          for k in range(5)))
    cache = tmp_path / "cache"
    proc = run_itogen("estimate", "--urdf", robot_urdf("double_pendulum"), "--data", record,
                      cwd=tmp_path, env={"ITOGEN_CACHE_DIR": str(cache)}, timeout=120)
    assert_refused(proc, "missing or misnamed: qm_1, qm_2, qs_1, qs_2",
                   "not a record's column: q_1, q_2)", "`itogen force`")
    assert proc.stderr.split("not a record's column:")[1].startswith(" q_1, q_2)")
    assert not cache.exists(), "code was generated before the record was read"
