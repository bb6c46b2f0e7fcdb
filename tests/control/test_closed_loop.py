"""Closed-loop simulation through the generated ``closed_loop_sim_<law>`` (thesis §4.7).

Seeded reproducibility, stability against the thesis's Table 4.4 (hardware) figures, the
honest divergence of the literal thesis law, where and why a run diverges (it then ends with the
chunk in which it did), the JSON summary schema, the torque bound, a
small golden regression (compiled C and the CasADi VM), and the generated ``control_step``
replayed over a run's measurements.

Regenerate the golden file with ``ITOGEN_UPDATE_GOLDEN=1 python -m pytest
tests/control/test_closed_loop.py -k golden`` and commit it with the change that explains the diff.
"""

from __future__ import annotations

import json
import os
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import itogen
from itogen.runtime.control.simulate import (
    CAUSES,
    PER_JOINT,
    first_divergence,
    initial_state,
    metrics,
    run_seed,
    simulate,
)
from itogen.runtime.core import loader
from itogen.runtime.core.scenario import load_scenario

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "closed_loop_fixed_test_a.json"
#: Short runs keep this file fast; 2 s covers the transient and one reference period.
DURATION = 2.0
SEEDS = 3
#: Thesis Table 4.4, hardware RMS position error [rad]: joint 1, joint 3.
TABLE_4_4 = {"test-a": (6.09e-3, 13.09e-3), "test-b": (8.34e-3, 15.76e-3)}
SUMMARY_KEYS = {"scenario", "law", "seeds", "rms_position", "rms_position_after_1s",
                "rms_position_transient", "rms_position_steady", "rms_velocity",
                "rms_velocity_transient", "rms_velocity_steady", "rms_observer_position",
                "rms_observer_velocity", "chatter_torque", "chatter_gain", "max_abs_torque",
                "saturated_samples", "diverged", "diverged_runs", "scenario_data", "wall_time_s",
                "samples_per_s"}
RMS_KEYS = PER_JOINT   # one value per joint: RMS errors and the torque chatter
RUN_FIELDS = ("t", "x", "x_d", "x_hat", "tau", "Kp", "Kd", "status", "z", "qddot_d")


def scenario(name="test-a", duration=DURATION):
    sc = load_scenario(name)
    sc.data["duration"] = duration
    return sc


@pytest.fixture(scope="module")
def gen():
    """The Phantom's generated Functions, compiled (or the VM when there is no compiler)."""
    return itogen.load("phantom_omni")


@pytest.fixture(scope="module")
def vm(tmp_path_factory):
    """The same model forced onto the serialized Functions (no compiler reachable)."""
    with pytest.MonkeyPatch.context() as mp, warnings.catch_warnings():
        warnings.simplefilter("ignore", loader.FallbackWarning)
        mp.setenv("CC", "/nonexistent/cc")
        mp.setenv("ITOGEN_CACHE_DIR", str(tmp_path_factory.mktemp("vm-cache")))
        mp.delenv("ITOGEN_REQUIRE_COMPILED", raising=False)
        generated = itogen.load("phantom_omni")
    assert not generated.compiled
    return generated


def covariance_overflow(duration=3.0):
    """Torque noise so large that the EKF's predicted covariance overflows in the first
    sample, while its mean (noise-free) stays finite."""
    sc = scenario(duration=duration)
    sc.data["sigma_w"] = 1e200
    return sc


def summary(name, law, seeds=SEEDS, **kwargs):
    return simulate(scenario(name), law, seeds=seeds, progress=False, **kwargs)


# -- reproducibility ---------------------------------------------------------------------------


@pytest.mark.parametrize("law", ["fixed", "lyapunov", "thesis", "workbook"])
def test_same_seed_is_bit_identical(gen, law):
    a, b = (run_seed(gen, scenario(), law, 7) for _ in range(2))
    for field in RUN_FIELDS:
        assert np.array_equal(getattr(a, field), getattr(b, field), equal_nan=True), field


def test_different_seeds_differ(gen):
    a, b = (run_seed(gen, scenario(), "fixed", seed) for seed in (0, 1))
    assert np.array_equal(a.x[:, 0], b.x[:, 0])          # both start at x_d(0)
    assert np.array_equal(a.x_d, b.x_d)
    assert not np.array_equal(a.z, b.z)
    assert np.min(np.abs(a.x[:, 1:] - b.x[:, 1:]).max(axis=0)) > 0  # every later sample


def test_summary_is_the_seeds_metrics(gen):
    """Seed k of a campaign is base_seed + k; the summary is mean and std over them."""
    sc = scenario()
    s = simulate(sc, "lyapunov", seeds=2, base_seed=5, progress=False)
    bit = gen.manifest["layouts"]["status_bits"]["saturated"]
    per_seed = [metrics(run_seed(gen, sc, "lyapunov", seed), gen.n, bit) for seed in (5, 6)]
    for key in RMS_KEYS:
        stack = np.array([m[key] for m in per_seed])
        assert s[key]["mean"] == stack.mean(axis=0).tolist(), key
        assert s[key]["std"] == stack.std(axis=0).tolist(), key
    assert s["max_abs_torque"] == np.max([m["max_abs_torque"] for m in per_seed], axis=0).tolist()
    gain = np.array([m["chatter_gain"] for m in per_seed])
    assert (s["chatter_gain"]["mean"], s["chatter_gain"]["std"]) == (gain.mean(), gain.std())
    again = simulate(sc, "lyapunov", seeds=2, base_seed=5, progress=False)
    for key in SUMMARY_KEYS - {"wall_time_s", "samples_per_s"}:
        assert again[key] == s[key], key


# -- stability and accuracy ------------------------------------------------------------------


@pytest.mark.parametrize("name", ["test-a", "test-b"])
@pytest.mark.parametrize("law", ["fixed", "lyapunov"])
def test_stable_laws_beat_table_4_4_hardware(name, law):
    s = summary(name, law)
    assert s["diverged"] == 0
    mean = np.array(s["rms_position"]["mean"])
    assert np.all(mean < TABLE_4_4[name]), f"{law}/{name}: RMS {mean} vs Table 4.4 {TABLE_4_4}"
    assert np.all(np.array(s["rms_observer_position"]["mean"]) < mean)


def test_thesis_law_is_reported_diverged_without_crashing():
    s = summary("test-a", "thesis")
    assert s["diverged"] == SEEDS
    assert s["saturated_samples"] > 0
    json.dumps(s, allow_nan=False)  # non-finite metrics become null, the JSON stays valid


# -- divergence ------------------------------------------------------------------------------


def test_first_divergence_names_the_first_sample_and_its_cause():
    n, K, bit = 2, 6, 8
    x, x_hat, tau = np.zeros((2 * n, K)), np.zeros((2 * n, K)), np.zeros((n, K))
    status, nxt = np.zeros(K), np.zeros((3, K))

    def first(q_limit=10.0):
        return first_divergence(x, x_hat, tau, status, nxt, nonfinite_bit=bit, q_limit=q_limit)

    assert first() is None
    x[0, 5] = 11.0                                   # |q| beyond the limit
    assert first() == (5, CAUSES.index("|q| > 10 rad")) and first(None) is None
    status[4] = bit | 4                             # the bit with the handed-on state finite
    assert first() == (4, CAUSES.index("torque"))
    nxt[1, 3], status[3] = np.nan, bit
    assert first() == (3, CAUSES.index("covariance or observer state"))
    x_hat[3, 2] = np.inf
    assert first() == (2, CAUSES.index("estimate"))
    x[2, 2] = np.nan                                # at the same sample the plant comes first
    assert first() == (2, CAUSES.index("plant state"))


def test_a_diverging_run_ends_with_its_chunk_and_is_measured_before_it(gen):
    """The thesis law leaves |q| ≤ 10 rad in its second second: the run ends at 2 s of 3, and
    its metrics are those of the samples before the divergence."""
    run = run_seed(gen, scenario(duration=3.0), "thesis", 0)
    where = run.divergence
    assert 1000 <= where["sample"] < 2000 and run.t.size == 2000
    assert where["cause"] == "|q| > 10 rad" and where["t"] == run.t[where["sample"]]
    q = np.abs(run.x[:2])
    assert q[:, where["sample"]].max() > 10 >= q[:, :where["sample"]].max()
    bit = gen.manifest["layouts"]["status_bits"]["saturated"]
    m = metrics(run, gen.n, bit)
    before = replace(run.before_divergence(), diverged_sample=-1, diverged_cause=-1)
    assert before.t.size == where["sample"]
    m_before = metrics(before, gen.n, bit)
    for key in RMS_KEYS + ("max_abs_torque", "saturated_samples"):
        assert np.array_equal(m[key], m_before[key]), key
    assert (m["diverged"], m["diverged_sample"], m["diverged_t"]) == (True, where["sample"],
                                                                      where["t"])
    assert not m_before["diverged"] and m_before["diverged_sample"] == -1


@pytest.mark.parametrize(("change", "cause", "sample"), [
    ("overflow", "covariance or observer state", 0), ("sigma_w", "plant state", 1)])
def test_non_finite_loops_are_diverged_where_they_turn(gen, change, cause, sample):
    sc = covariance_overflow() if change == "overflow" else scenario(duration=3.0)
    observer = None
    sc.data["sigma_w"] = sc.data["sigma_w"] if change == "overflow" else 1e6
    with np.errstate(all="ignore"):
        run = run_seed(gen, sc, "lyapunov", 4, observer=observer)
    assert run.divergence == {"sample": sample, "t": sample * sc.data["dt"], "cause": cause}
    assert run.t.size == gen.manifest["layouts"]["chunk"]          # one chunk of three
    s = simulate(sc, "lyapunov", seeds=2, base_seed=4, observer=observer, progress=False)
    assert s["diverged"] == 2
    assert s["diverged_runs"] == [{"seed": seed, "sample": sample, "t": sample * sc.data["dt"],
                                   "cause": cause} for seed in (4, 5)]
    json.dumps(s, allow_nan=False)


def test_workbook_law_runs():
    s = summary("test-a", "workbook")
    assert s["diverged"] == 0 and s["saturated_samples"] == 0
    assert all(np.isfinite(v) and v > 0 for v in s["rms_position"]["mean"])


# -- summary schema and torque bound ----------------------------------------------------------


@pytest.mark.parametrize("law", ["fixed", "thesis"])
def test_summary_has_exactly_the_schema(gen, law):
    s = summary("test-a", law, seeds=2)
    assert set(s) == SUMMARY_KEYS
    assert (s["scenario"], s["law"], s["seeds"]) == ("test-a", law, 2)
    for key in RMS_KEYS:
        assert set(s[key]) == {"mean", "std"}, key
        for part in ("mean", "std"):
            assert len(s[key][part]) == gen.n, (key, part)
    assert len(s["max_abs_torque"]) == gen.n
    for key in ("saturated_samples", "diverged"):
        assert isinstance(s[key], int) and not isinstance(s[key], bool), key
    assert len(s["diverged_runs"]) == s["diverged"] == (2 if law == "thesis" else 0)
    for entry, seed in zip(s["diverged_runs"], (0, 1)):
        assert set(entry) == {"seed", "sample", "t", "cause"} and entry["seed"] == seed
        assert entry["cause"] == "|q| > 10 rad" and 0 < entry["t"] < DURATION
    assert s["scenario_data"] == scenario().data
    assert s["wall_time_s"] > 0 and s["samples_per_s"] > 0
    assert json.loads(json.dumps(s, allow_nan=False)) == s


@pytest.mark.parametrize("law", ["fixed", "lyapunov", "thesis", "workbook"])
def test_torque_never_exceeds_tau_max(gen, law):
    sc = scenario()
    tau_max = sc.data["tau_max"]
    run = run_seed(gen, sc, law, 0)
    assert np.all(np.abs(run.tau) <= tau_max)
    saturated = (run.status.astype(int) & gen.manifest["layouts"]["status_bits"]["saturated"]) > 0
    # A saturated sample has a joint exactly at the bound; an unsaturated one has none.
    assert np.all(np.max(np.abs(run.tau[:, saturated]), axis=0) == tau_max)
    assert np.all(np.max(np.abs(run.tau[:, ~saturated]), axis=0) < tau_max)
    if law == "thesis":
        assert saturated.any()


# -- golden regression -----------------------------------------------------------------------

GOLDEN_SEED, GOLDEN_DURATION = 0, 0.5
GOLDEN_SAMPLES = [0, 1, 10, 100, 250, 499]
GOLDEN_METRICS = ("rms_position", "rms_velocity", "rms_observer_position",
                  "rms_observer_velocity", "max_abs_torque")
#: Relative to each stored signal's largest entry: far above the 1e-16 rounding differences
#: between compilers, far below any change of the model, observer or law.
GOLDEN_RTOL = 1e-9


def golden_payload(generated) -> dict:
    sc = scenario("test-a", GOLDEN_DURATION)
    run = run_seed(generated, sc, "fixed", GOLDEN_SEED)
    m = metrics(run, generated.n, generated.manifest["layouts"]["status_bits"]["saturated"])
    return {
        "about": "Golden closed-loop run: scenario test-a, law fixed, seed 0, 0.5 s. "
                 "Regenerate: ITOGEN_UPDATE_GOLDEN=1 python -m pytest "
                 "tests/control/test_closed_loop.py -k golden",
        "scenario": "test-a", "law": "fixed", "seed": GOLDEN_SEED, "duration": GOLDEN_DURATION,
        "rtol": GOLDEN_RTOL,
        "metrics": {key: m[key].tolist() for key in GOLDEN_METRICS}
        | {"saturated_samples": m["saturated_samples"], "diverged": m["diverged"]},
        "samples": {"index": GOLDEN_SAMPLES}
        | {key: getattr(run, key)[:, GOLDEN_SAMPLES].tolist() for key in ("x", "x_hat", "tau")},
    }


def compare_golden(got: dict, golden: dict) -> None:
    rtol = golden["rtol"]
    for key in GOLDEN_METRICS:
        expected = np.array(golden["metrics"][key])
        err = np.abs(np.array(got["metrics"][key]) - expected)
        assert np.all(err <= rtol * np.abs(expected)), (key, got["metrics"][key], expected)
    for key in ("saturated_samples", "diverged"):
        assert got["metrics"][key] == golden["metrics"][key], key
    assert got["samples"]["index"] == golden["samples"]["index"]
    for key in ("x", "x_hat", "tau"):
        expected = np.array(golden["samples"][key])
        err = np.abs(np.array(got["samples"][key]) - expected).max()
        assert err <= rtol * np.abs(expected).max(), (key, err)


@pytest.mark.filterwarnings("ignore:Mean of empty slice:RuntimeWarning")
@pytest.mark.parametrize("path", ["compiled", "vm"])
def test_golden_fixed_run(request, path):
    generated = request.getfixturevalue("gen" if path == "compiled" else "vm")
    if path == "compiled" and not generated.compiled:
        pytest.skip("no C compiler: the compiled path is not available")
    got = golden_payload(generated)
    if os.environ.get("ITOGEN_UPDATE_GOLDEN") == "1" and path == "compiled":
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps(got, indent=1) + "\n")
    assert GOLDEN.is_file(), f"{GOLDEN} missing; run with ITOGEN_UPDATE_GOLDEN=1 to write it"
    compare_golden(got, json.loads(GOLDEN.read_text()))


def test_golden_comparison_detects_a_change(gen):
    """The comparison is not vacuous: a 1e-7 relative change of one sample is caught."""
    golden = json.loads(GOLDEN.read_text())
    changed = json.loads(GOLDEN.read_text())
    changed["samples"]["x"][0][-1] *= 1 + 1e-7
    compare_golden(golden, golden)
    with pytest.raises(AssertionError):
        compare_golden(changed, golden)


# -- control_step replayed over a run --------------------------------------------------------


def unpack(vector, layout):
    out, k = {}, 0
    for name, size in layout:
        out[name] = vector[k:k + size]
        k += size
    return out


@pytest.mark.parametrize("law", ["lyapunov", "fixed", "workbook", "thesis"])
def test_control_step_replays_closed_loop_sim(gen, law):
    """The generated control_step_<law>, fed the run's measurements and its own observer
    state, gives the closed loop's estimate, torque, gains and status at every sample."""
    sc = scenario(duration=1.0)
    run = run_seed(gen, sc, law, 3)
    n, lay = gen.n, gen.manifest["layouts"]
    step = getattr(gen, f"control_step_{law}")
    ctrl = sc.ctrl_vector(lay["ctrl"], n)
    st = unpack(initial_state(gen, sc, run.x_d[:, 0]), lay["loop_state"])
    x_hat, P, aux = st["x_hat"], st["P"].reshape(2 * n, 2 * n, order="F"), st["aux"]
    tau_prev, K_prev = st["tau_prev"], st["K_prev"].reshape(n, 2 * n, order="F")
    got = {key: [] for key in ("x_hat", "tau", "Kp", "Kd", "status")}
    for k in range(run.t.size):
        out = step(z=run.z[:, k], x_hat=x_hat, P=P, aux=aux, x_d=run.x_d[:, k],
                   qddot_d=run.qddot_d[:, k], tau_prev=tau_prev, K_prev=K_prev, ctrl=ctrl,
                   theta=gen.theta_nominal)
        out = {key: np.array(v) for key, v in out.items()}
        got["x_hat"].append(out["x_post"].ravel())
        got["tau"].append(out["tau"].ravel())
        got["Kp"].append(out["Kp"].ravel(order="F"))
        got["Kd"].append(out["Kd"].ravel(order="F"))
        got["status"].append(out["status"].item())
        x_hat, P, aux = out["x_next"], out["P_next"], out["aux_next"]
        tau_prev, K_prev = out["tau"], np.hstack([out["Kp"], out["Kd"]])
    for key, values in got.items():
        expected = np.atleast_2d(getattr(run, key))
        actual = np.array(values).T.reshape(expected.shape)
        scale = max(np.abs(expected).max(), np.finfo(float).tiny)
        err = np.abs(actual - expected).max()
        assert err <= 1e-12 * scale, f"{law}: {key} differs by {err:.3e} (scale {scale:.3e})"
