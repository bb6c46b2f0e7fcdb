"""Records that cannot be estimated from, refused in one line: a slave that diverged (NaN or
±inf; simulated, written by ``simulate-slave`` or read with ``--data``), normal equations that
overflow, and a Monte Carlo record of either kind, named by its trial."""

from __future__ import annotations

import numpy as np
import pytest

import itogen
from itogen.runtime.core.records import DataError, Record, first_non_finite, refuse_non_finite
from itogen.runtime.core.scenario import load_scenario
from itogen.runtime.estimation.accuracy import monte_carlo
from itogen.runtime.estimation.estimate import EstimationError
from tests.helpers import run_itogen, stderr_lines

#: ch6-thesis-noise's slave (σ_E² = 0.01) is not finite from this sample on (seed 0, 5000).
THESIS_NOISE_FIRST = 1356


def assert_refused(proc, *needles):
    """Exit 2, one line on stderr (progress bars aside) naming the problem, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = stderr_lines(proc.stderr)
    assert len(lines) == 1 and lines[0].startswith("itogen: error: "), proc.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


@pytest.fixture(scope="module")
def gen():
    """Loaded (and compiled into the session cache) before any subprocess needs it."""
    return itogen.load("phantom_omni")


def test_first_non_finite_is_the_earliest_sample():
    qm, qs = np.zeros((2, 10)), np.zeros((2, 10))
    assert first_non_finite({"qm": qm, "qs": qs}) is None
    qs[0, 7], qm[1, 5] = np.inf, np.nan
    assert first_non_finite({"qm": qm, "qs": qs}) == ("qm", 1, 5)
    qs[1, 5] = -np.inf
    assert first_non_finite({"qs": qs, "qm": qm}) == ("qs", 1, 5)     # arrays in their order
    record = Record(dt=0.01, qm=qm, qs=qs, tau=np.zeros((2, 10)))
    with pytest.raises(DataError, match=r"^r: qm_2 \(joint 2\) is nan from sample 5 "
                                        r"\(t = 0.05 s\): the slave diverged; not written$"):
        refuse_non_finite(record, "r", then="not written")


def test_simulate_slave_refuses_a_diverged_slave_and_writes_nothing(gen, tmp_path):
    proc = run_itogen("simulate-slave", "--scenario", "ch6-thesis-noise", "--out", "rec.csv",
                  cwd=tmp_path)
    assert_refused(proc, "scenario ch6-thesis-noise, seed 0", f"sample {THESIS_NOISE_FIRST} ",
                   "qs_1 (joint 1)", "the slave diverged", "rec.csv not written")
    assert not (tmp_path / "rec.csv").exists()


def test_estimate_refuses_a_diverged_simulated_record(gen, tmp_path):
    proc = run_itogen("estimate", "--scenario", "ch6-thesis-noise", cwd=tmp_path)
    assert_refused(proc, f"from sample {THESIS_NOISE_FIRST} ", "joint 1", "the slave diverged")


def test_estimate_names_the_joint_and_sample_of_a_non_finite_file(gen, tmp_path):
    ok = tmp_path / "ok.csv"
    assert run_itogen("simulate-slave", "--scenario", "ch6", "--samples", 400, "--out", ok,
                  cwd=tmp_path).returncode == 0
    lines = ok.read_text().splitlines()
    fields = lines[251].split(",")
    fields[4] = "-inf"                                 # qs_2 of sample 250, on line 252
    lines[251] = ",".join(fields)
    (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n")
    assert_refused(run_itogen("estimate", "--data", "bad.csv", cwd=tmp_path),
                   "non-finite value in qs_2 (joint 2) at row 252 (sample 250)")


@pytest.mark.parametrize("method", ["ls", "linearized", "nlp"])
def test_estimate_refuses_normal_equations_that_overflow(gen, tmp_path, method):
    """A finite record whose sums overflow gave `LinAlgError: SVD did not converge`."""
    ok = tmp_path / "ok.csv"
    run_itogen("simulate-slave", "--scenario", "ch6", "--samples", 400, "--out", ok, cwd=tmp_path)
    data = np.loadtxt(ok, delimiter=",", skiprows=1)
    data[200:, 3] = 1e200
    np.savetxt(tmp_path / "huge.csv", data, delimiter=",", comments="", fmt="%.17g",
               header=ok.read_text().splitlines()[0])
    assert_refused(run_itogen("estimate", "--data", "huge.csv", "--method", method, cwd=tmp_path),
                   "normal equations are not finite")


@pytest.mark.parametrize("executor", ["serial", "processes"])
def test_monte_carlo_names_the_trial_whose_slave_diverged(gen, tmp_path, executor):
    """With 350 samples the record of seed 0 stays finite, trial 0's (seed 1000) does not."""
    proc = run_itogen("estimate", "--scenario", "ch6-thesis-noise", "--samples", 350, "--trials", 3,
                  "--executor", executor, cwd=tmp_path)
    assert_refused(proc, "Monte Carlo trial 0 (seed 1000): qs_1 (joint 1)", "the slave diverged")


def test_monte_carlo_names_the_trial_without_information(gen):
    """Master at rest and σ_E = 1e-300: the slave never leaves it, J₀ = 0."""
    sc = load_scenario("ch6", kind="ch6")
    sc.data["sigma_e"], sc.data["master"]["amplitude"] = 1e-300, [0.0, 0.0]
    with pytest.raises(EstimationError, match=r"^Monte Carlo trial 0 \(seed 1000\): the "
                                              "information matrix is singular"):
        monte_carlo(gen, sc, trials=2, samples=300, executor="serial", progress=False)
