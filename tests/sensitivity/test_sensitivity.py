"""Chapter 5: predicted mean-square error, its gradients and terms, bounds, worst case."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import itogen
from itogen.runtime.core.campaign import model_reference
from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.memo import Memo
from itogen.runtime.core.scenario import load_scenario
from itogen.runtime.report.context import ReportContext
from itogen.runtime.sensitivity import analysis as sensitivity
from itogen.runtime.sensitivity import bounds as sb
from itogen.runtime.sensitivity import worst_case
from tests.helpers import robot_urdf, stderr_lines
from tests.sensitivity.test_result import DEFINED, UNDEFINED

KEYS = {"mse_predicted", "terms", "bound_printed", "bound_terms", "bound_holds",
        "mse_monte_carlo", "grad_check_max_rel_error", "worst_case", "A_printed_vs_exact_rel",
        "bounds_printed_d", "bounds_corrected_d", "phi_norm_exceeds_exp", "X2_linearity",
        "not_defined"}


@pytest.fixture(scope="module")
def result():
    from itogen.runtime.sensitivity.run import run_sensitivity

    return run_sensitivity("test-a", law="fixed", trials=8, progress=False,
                           campaign={"executor": "serial"})


def test_json_has_the_issue_schema(result):
    assert KEYS <= set(result.as_dict())
    assert list(result.as_dict()) == DEFINED         # the keys and their order, as they were
    assert set(result.terms) == {"X1", "X2", "X3", "X4"}
    assert set(result.bound_holds) == {"printed", "terms"}
    assert {"mean", "std", "trials"} <= set(result.mse_monte_carlo)
    assert {"theta", "mse_predicted", "mse_simulated"} <= set(result.worst_case)
    json.dumps(result.as_dict())   # plain data


def test_terms_add_up_and_gradient_matches_differences(result):
    t = result.terms
    assert abs(sum(t.values()) - result.mse_predicted) <= 1e-12 * result.mse_predicted
    assert result.grad_check_max_rel_error <= 1e-5


def test_prediction_within_monte_carlo_error(result):
    mc = result.mse_monte_carlo
    assert abs(result.mse_predicted - mc["mean"]) <= 4 * mc["std_of_mean"]


def test_worst_case_is_in_the_box_and_worse_than_nominal(result):
    gen = itogen.load("phantom_omni")
    theta = np.array(result.worst_case["theta"])
    lo, hi = gen.theta_nominal - gen.theta_halfwidth, gen.theta_nominal + gen.theta_halfwidth
    assert np.all(theta >= lo) and np.all(theta <= hi)
    wc = result.worst_case
    assert wc["mse_predicted"] > wc["mse_nominal_predicted"]
    assert abs(wc["mse_predicted"] - wc["mse_simulated"]) <= 4 * wc["mse_simulated_std_of_mean"]


def test_monte_carlo_is_the_same_on_processes_and_serially():
    gen = itogen.load("phantom_omni")
    sc = load_scenario("test-a")
    theta = gen.theta_nominal + 0.5 * gen.theta_halfwidth
    serial = sensitivity.measured_mse(gen, sc, "fixed", theta, 4,
                                      campaign={"executor": "serial"})
    procs = sensitivity.measured_mse(gen, sc, "fixed", theta, 4,
                                     campaign={"executor": "processes"})
    assert np.array_equal(serial, procs)


def test_cli_refuses_a_law_without_generated_error_dynamics():
    proc = subprocess.run([sys.executable, "-m", "itogen.runtime.cli", "sensitivity", "--law",
                           "thesis"], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def lyapunov_result():
    from itogen.runtime.sensitivity.run import run_sensitivity

    return run_sensitivity("test-a", law="lyapunov", trials=8, progress=False,
                           campaign={"executor": "serial"})


def test_printed_d_is_the_matrix_size_and_corrected_d_the_condition_number(result):
    gen = itogen.load("phantom_omni")
    const = result.bound_constants
    printed, corrected = result.bounds_printed_d, result.bounds_corrected_d
    assert printed["d"] == 4 * gen.n == const["m"]          # ξ = [e; k] has 4n entries
    assert corrected["d"] == const["d"] > printed["d"]
    for b in (printed, corrected):
        again = sb.bounds(const, dA=result.delta_A_norm, dtheta=result.delta_theta_norm,
                          d=b["d"])
        assert again["sum"] == b["sum"] and again["printed"] == b["printed_5_28"]
        assert b["holds_terms"] == (b["sum"] >= result.mse_predicted)
    # (5.24) scales as d², so the two readings' X1 bounds differ by (κ/m)²
    ratio = corrected["terms_5_24_to_5_27"][0] / printed["terms_5_24_to_5_27"][0]
    assert ratio == pytest.approx((corrected["d"] / printed["d"]) ** 2, rel=1e-12)
    assert result.bound_terms == corrected["sum"]          # the first version's keys


def test_phi_norm_ratio_on_a_non_normal_2x2():
    # Φ(s) = e^{−s} [[1, a s], [0, 1]] for A = [[−1, a], [0, −1]]; α0 = 1, so the ratio at
    # lag s is σ_max([[1, a s], [0, 1]]) = a s/2 + √(1 + (a s/2)²), largest at the window.
    from scipy.linalg import expm

    a, dt, window = 30.0, 1e-3, 0.5
    steps = np.repeat(expm(np.array([[-1.0, a], [0.0, -1.0]]) * dt)[None], 800, axis=0)
    got = sb.phi_norm_ratio(steps, dt, 1.0, start_every=400, window=window)
    h = a * window / 2
    assert got["worst_ratio"] == pytest.approx(h + np.sqrt(1 + h * h), rel=1e-9)
    assert got["at_lag_s"] == pytest.approx(window)
    normal = np.repeat(expm(np.diag([-1.0, -2.0]) * dt)[None], 800, axis=0)
    assert sb.phi_norm_ratio(normal, dt, 1.0, window=window)["worst_ratio"] <= 1 + 1e-12


def test_phi_norm_flags_match_the_worst_ratio(result):
    phi = result.phi_norm_check
    assert result.phi_norm_exceeds_exp == phi["worst_ratio"]
    assert phi["holds_printed"] == (phi["worst_ratio"] <= 1.0)
    assert phi["holds_with_kappa"] == (phi["worst_ratio"] <= result.bound_constants["d"])


def test_X2_is_first_order_in_delta_A(result):
    x2 = result.X2_linearity
    assert x2["X2_first_order"][0] == pytest.approx(result.terms["X2"], rel=1e-12)
    # the measured change of the noise part scales as ‖δA‖^p: p near 1 (first order), not 2
    p = np.log(abs(x2["ratio_cov_change"])) / np.log(x2["ratio_dA"])
    assert 0.75 < p < 1.25
    assert x2["ratio_dA_squared"] == pytest.approx(x2["ratio_dA"] ** 2)


def test_figure_bound_at_the_perturbed_point_is_the_tables(result, tmp_path):
    from itogen.runtime.sensitivity.plots import plot_sensitivity
    from itogen.runtime.sensitivity.run import figure_data

    gen, sc = itogen.load("phantom_omni"), load_scenario("test-a")
    gain = 1 + sensitivity.GAIN_PERTURBATION
    theta = gen.theta_nominal + sensitivity.THETA_PERTURBATION * gen.theta_halfwidth
    const = sb.trajectory_constants(gen, sensitivity.with_gain(sc, gain), "fixed", theta)
    const.pop("phi_xi")
    data = figure_data(gen, sc, "fixed", const, trials=2, scales=[1.0, gain],
                       positions=[0.0, sensitivity.THETA_PERTURBATION])
    point = data["perturbed"]
    assert point["bounds"]["corrected_d"]["sum"] == result.bound_terms
    assert point["bounds"]["corrected_d"]["printed"] == result.bound_printed
    assert point["bounds"]["printed_d"]["sum"] == result.bounds_printed_d["sum"]
    assert point["mse"] == result.mse_predicted
    for panel in (data["gain"], data["theta"]):      # both curves pass through the point
        assert panel["bounds"]["corrected_d"]["sum"][1] == result.bound_terms
        assert panel["predicted"][1] == result.mse_predicted
    assert plot_sensitivity(data, tmp_path / "s.png").stat().st_size > 0


def test_lyapunov_law_says_what_is_not_defined_and_why(result, lyapunov_result):
    ly = lyapunov_result
    assert ly.prediction_valid == (ly.A_exact_alpha0 > 0)
    if not ly.prediction_valid:
        assert ly.bound_terms is None and ly.bounds_printed_d is None
        assert list(ly.as_dict()) == UNDEFINED
        assert f"{-ly.A_exact_alpha0:+.3g}" in ly.not_defined["bound_terms"]
    rest = ly.rest_linearisation
    assert (ly.worst_case is None) == (rest["spectral_radius"] >= 1.0
                                          or "worst_case" in ly.not_defined)
    if ly.worst_case is None:
        assert f"{rest['spectral_radius']:.6f}" in ly.not_defined["worst_case"]
    assert result.rest_linearisation["spectral_radius"] < 1.0   # fixed gains: it exists
    json.dumps(ly.as_dict())


def test_quick_reproduce_skips_chapter_5():
    from itogen.runtime.sensitivity.report import section_sensitivity

    added, ctx = [], ReportContext(quick=True, out=Path("/nonexistent"))
    section_sensitivity(type("R", (), {"add": lambda self, t, b: added.append(b)})(), ctx)
    assert "sensitivity" not in ctx.results and "Not run" in added[0]


def test_a_case_is_predicted_and_differentiated_once_per_memo(monkeypatch):
    """The terms and the gradient check ask for the same adjoint sweep (~3 s): the second ask of
    one memo is answered from it, a caller that changes its answer does not change the memo,
    another memo (or none) computes afresh."""
    from types import SimpleNamespace

    calls = []

    def _gradient(gen, scenario, law, theta_plant):
        calls.append(theta_plant.copy())
        return {"cov": 1.0, "omega0": 2.0, "zeta0": 3.0, "theta": np.zeros(theta_plant.size)}

    monkeypatch.setattr(sensitivity, "_gradient", _gradient)
    gen = SimpleNamespace(folder="model", compiled=True)
    scenario = SimpleNamespace(data={"gain": {"omega0": 40.0}})
    memo = Memo()
    first = sensitivity.gradient(gen, scenario, "fixed", [1.0, 2.0], memo=memo)
    first["theta"][0] = 9.0
    again = sensitivity.gradient(gen, scenario, "fixed", [1.0, 2.0], memo=memo)
    other = sensitivity.gradient(gen, scenario, "fixed", [1.0, 2.5], memo=memo)
    assert len(calls) == 2 and again["theta"][0] == 0.0
    assert other["omega0"] == 2.0 and calls[1][1] == 2.5
    sensitivity.gradient(gen, scenario, "fixed", [1.0, 2.0], memo=Memo())
    sensitivity.gradient(gen, scenario, "fixed", [1.0, 2.0])
    assert len(calls) == 4


def test_table_says_when_a_prediction_comes_from_an_unstable_linearisation(result):
    from itogen.runtime.sensitivity.report import _table

    unstable = dataclasses.replace(result, prediction_valid=False)
    line = next(row for row in _table({"fixed": result, "lyapunov": unstable}).splitlines()
                if row.startswith("| linearised prediction / Monte Carlo"))
    stable_cell, unstable_cell = (c.strip() for c in line.strip("|").split("|")[1:])
    assert float(stable_cell) == pytest.approx(result.prediction_over_monte_carlo, rel=5e-3)
    assert unstable_cell.startswith(stable_cell) and "unstable" in unstable_cell


def test_a_non_finite_prediction_is_one_line(tmp_path):
    """σ_w = 1e200: the linearised covariance overflows in the first prediction."""
    (tmp_path / "loud.toml").write_text("sigma_w = 1e200\n")
    proc = subprocess.run([sys.executable, "-m", "itogen.runtime.cli", "sensitivity", "--scenario",
                           "loud.toml", "--trials", "2", "--executor", "serial"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    lines = stderr_lines(proc.stderr)
    assert len(lines) == 1 and "predicted E‖ξ‖² of loud, law fixed, is not finite" in lines[0]


def test_a_non_finite_monte_carlo_run_names_its_seed():
    """σ_w = 1e6: the plant state is not finite after one sample; the run stops there."""
    gen = itogen.load("phantom_omni")
    sc = load_scenario("test-a")
    sc.data["sigma_w"], sc.data["duration"] = 1e6, 3.0
    r = sensitivity.seed_mse(3, data=sc.data, source=sc.source, law="fixed",
                             model=model_reference(gen), theta_plant=list(gen.theta_nominal))
    assert np.isnan(r["mse"]) and (r["diverged_sample"], r["diverged_cause"]) == (1, 0)
    with pytest.raises(ItogenError, match=r"run of test-a, law fixed, seed 2 diverged at "
                                          r"t = 0.001 s \(sample 1\): plant state not finite"):
        sensitivity.measured_mse(gen, sc, "fixed", gen.theta_nominal, 2, base_seed=2,
                                 campaign={"executor": "serial"})


@pytest.fixture(scope="module")
def urdf_result():
    """Chapter 5 for a URDF robot (a damped double pendulum: its folder with the chained
    linearisation is generated on first use)."""
    from itogen.runtime.sensitivity.run import run_sensitivity

    return run_sensitivity(law="fixed", trials=8, progress=False,
                           campaign={"executor": "serial"},
                           urdf=str(robot_urdf("double_pendulum")))


def test_a_urdf_robot_gets_the_phantoms_outputs(urdf_result):
    r = urdf_result
    assert KEYS <= set(r.as_dict())
    json.dumps(r.as_dict())
    mc = r.mse_monte_carlo
    assert abs(r.mse_predicted - mc["mean"]) <= 3 * mc["std_of_mean"]
    assert r.grad_check_max_rel_error <= 1e-5
    assert r.parameters["grad_check_max_rel_error"] <= 1e-5
    assert r.worst_case is not None, r.not_defined


def test_a_urdf_robots_parameters_are_ranked_with_units(urdf_result):
    from itogen.runtime.core.loader import load

    ranking = urdf_result.parameters
    rows, top = ranking["all"], ranking["top"]
    assert len(top) == 5 and len(rows) == len(load(urdf_result.model_folder).theta_nominal)
    effects = [row["effect_over_halfwidth"] for row in rows]
    assert effects == sorted(effects, reverse=True) and effects[0] > 0
    units = {row["parameter"]: row["gradient_unit"] for row in rows}
    assert units["mass"] == "E‖ξ‖² per kg" and units["ixx"] == "E‖ξ‖² per kg·m²"
    assert units["damping"] == "E‖ξ‖² per N·m·s/rad"
    assert sum(ranking["by_body"].values()) == pytest.approx(sum(effects))


def test_a_urdf_robots_worst_case_is_in_the_box_and_worse_than_nominal(urdf_result):
    from itogen.runtime.core.loader import load

    gen = load(urdf_result.model_folder)
    wc = urdf_result.worst_case
    theta = np.array(wc["theta"])
    assert np.all(np.abs(theta - gen.theta_nominal) <= gen.theta_halfwidth * (1 + 1e-12))
    assert wc["mse_predicted"] > wc["mse_nominal_predicted"]
    assert abs(wc["mse_predicted"] - wc["mse_simulated"]) <= 4 * wc["mse_simulated_std_of_mean"]


def test_steady_mse_at_runtime_equals_the_generated_steady_state():
    """The runtime worst case's objective (Newton + discrete Lyapunov on mse_step's Φ, Γ) is
    the generated steady_state's value on the Phantom, whose linearisation is exact."""
    import copy

    gen = itogen.load("phantom_omni")
    rest = copy.deepcopy(load_scenario("test-a"))
    n = gen.n
    rest.data["reference"]["amplitude"] = [0.0] * n
    ctrl = rest.ctrl_vector(gen.manifest["layouts"]["ctrl"], n)
    x_d = np.concatenate([np.asarray(rest.data["reference"]["offset"]), np.zeros(n)])
    P, z0 = worst_case._steady_observer(gen, rest, "fixed", ctrl, x_d)
    s = worst_case._settled_state(gen, rest, "fixed", ctrl, x_d)
    theta = gen.theta_nominal + 0.7 * gen.theta_halfwidth
    value, z = worst_case.steady_mse(gen, "fixed", theta, state_rest=s, x_d=x_d, ctrl=ctrl,
                                      P=P)
    out = gen.fast("steady_state_fixed")(x=np.concatenate([theta, z]),
                                         p=np.concatenate([P, x_d, ctrl, gen.theta_nominal]))
    assert np.max(np.abs(np.ravel(out["g"]))) <= 1e-12          # z is its equilibrium
    assert np.asarray(out["mse"]).item() == pytest.approx(value, rel=1e-9)


def test_the_report_section_of_a_urdf_arm(urdf_result, monkeypatch):
    from itogen.runtime.sensitivity import run
    from itogen.runtime.sensitivity.report import (
        QUICK_ARM,
        QUICK_TRIALS,
        section_sensitivity_urdf,
        urdf_text,
    )

    text = urdf_text(urdf_result, "double_pendulum.urdf")
    assert "`itogen sensitivity --urdf double_pendulum.urdf`" in text
    assert f"| predicted E‖ξ‖² | {urdf_result.mse_predicted:.5g} |" in text
    top = [line for line in text.splitlines() if line.startswith("| ") and "`" in line]
    assert [line.split("`")[1] for line in top] == [
        row["name"] for row in urdf_result.parameters["top"]]

    class Report:
        def add(self, heading, body):
            self.added = (heading, body)

    asked = {}

    def recorded(**kwargs):       # the pendulum's result above, in place of a second run
        asked.update(kwargs)
        return urdf_result

    monkeypatch.setattr(run, "run_sensitivity", recorded)
    quick, ctx = Report(), ReportContext(quick=True, out=Path("/nonexistent"))
    section_sensitivity_urdf(quick, ctx)
    assert (QUICK_ARM, asked["trials"]) == ("double_pendulum", QUICK_TRIALS)
    assert asked["urdf"].endswith("double_pendulum.urdf") and asked["memo"] is ctx.memo
    assert ctx.result("sensitivity").urdf is urdf_result
    heading, body = quick.added
    assert heading == "Chapter 5 on a URDF arm: double_pendulum" and "Not run" not in body
    assert body.startswith(f"\n*Quick run*: the packaged double_pendulum (2 joints) with "
                           f"{QUICK_TRIALS} Monte Carlo runs, in place of ur5_robot with 20")
    assert text in body
