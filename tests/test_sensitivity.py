"""Chapter 5: predicted mean-square error, its gradients and terms, bounds, worst case."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import runtime
from runtime import sensitivity
from runtime.scenario import load_scenario

KEYS = {"mse_predicted", "terms", "bound_printed", "bound_terms", "bound_holds",
        "mse_monte_carlo", "grad_check_max_rel_error", "worst_case", "A_printed_vs_exact_rel"}


@pytest.fixture(scope="module")
def result():
    from runtime.sensitivity_run import run_sensitivity

    return run_sensitivity("test-a", law="fixed", trials=8, progress=False,
                           campaign={"executor": "serial"})


def test_json_has_the_issue_schema(result):
    assert KEYS <= set(result)
    assert set(result["terms"]) == {"X1", "X2", "X3", "X4"}
    assert set(result["bound_holds"]) == {"printed", "terms"}
    assert {"mean", "std", "trials"} <= set(result["mse_monte_carlo"])
    assert {"theta", "mse_predicted", "mse_simulated"} <= set(result["worst_case"])
    json.dumps(result)   # plain data


def test_terms_add_up_and_gradient_matches_differences(result):
    t = result["terms"]
    assert abs(sum(t.values()) - result["mse_predicted"]) <= 1e-12 * result["mse_predicted"]
    assert result["grad_check_max_rel_error"] <= 1e-5


def test_prediction_within_monte_carlo_error(result):
    mc = result["mse_monte_carlo"]
    assert abs(result["mse_predicted"] - mc["mean"]) <= 4 * mc["std_of_mean"]


def test_worst_case_is_in_the_box_and_worse_than_nominal(result):
    gen = runtime.load("phantom_omni")
    theta = np.array(result["worst_case"]["theta"])
    lo, hi = gen.theta_nominal - gen.theta_halfwidth, gen.theta_nominal + gen.theta_halfwidth
    assert np.all(theta >= lo) and np.all(theta <= hi)
    wc = result["worst_case"]
    assert wc["mse_predicted"] > wc["mse_nominal_predicted"]
    assert abs(wc["mse_predicted"] - wc["mse_simulated"]) <= 4 * wc["mse_simulated_std_of_mean"]


def test_monte_carlo_is_the_same_on_processes_and_serially():
    gen = runtime.load("phantom_omni")
    sc = load_scenario("test-a")
    theta = gen.theta_nominal + 0.5 * gen.theta_halfwidth
    serial = sensitivity.measured_mse(gen, sc, "fixed", theta, 4,
                                      campaign={"executor": "serial"})
    procs = sensitivity.measured_mse(gen, sc, "fixed", theta, 4,
                                     campaign={"executor": "processes"})
    assert np.array_equal(serial, procs)


def test_cli_refuses_a_law_without_generated_error_dynamics():
    proc = subprocess.run([sys.executable, "-m", "runtime.cli", "sensitivity", "--law",
                           "thesis"], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
