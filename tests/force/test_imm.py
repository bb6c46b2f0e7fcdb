"""The two-mode force filter (``itogen force --imm``): with equal modes it is the one-mode EKF;
its mixture and Markov chain are what they say; on the pendulum's stepped record its fitted modes
raise the likelihood and lower the filter's error at the step; the streaming observer (in C and
from Python) and the C program give its online columns."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess

import numpy as np
import pytest

from itogen.runtime.force.ekf import NoiseLevels, run_filter
from itogen.runtime.force.imm import Modes, _mixture, run_imm
from itogen.runtime.force.imm_c import step_halves
from tests.force.test_force_cli import (  # noqa: F401 (fixtures)
    PENDULUM,
    SIGMA_Q,
    pendulum_generated,
    record_file,
)
from tests.helpers import run_itogen
from tests.symbolic.force_records import stepped_record

LEVELS = NoiseLevels(sigma_q=SIGMA_Q, sigma_w=1e-4, sigma_f=(0.5, 0.3))


@pytest.fixture(scope="module")
def pendulum(pendulum_generated):  # noqa: F811
    import itogen

    gen = itogen.load(str(pendulum_generated))
    _, t, q, _, tau, ext = stepped_record(duration=1.2)
    z = q + SIGMA_Q * np.random.default_rng(5).standard_normal(q.shape)
    return gen, z, tau, ext


def test_equal_modes_are_the_one_mode_filter(pendulum):
    gen, z, tau, _ = pendulum
    step = gen.fast("force_observer_step")
    kw = {"dt": 1e-3, "theta": gen.theta_nominal, "levels": LEVELS}
    one = run_filter(step, z, tau, keep=True, **kw)
    two = run_imm(step, z, tau, modes=Modes(1.0, 1.0, 0.5, 0.02), keep=True, **kw)
    np.testing.assert_allclose(two["tau_ext"], one["tau_ext"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(two["cov"], one["cov"], rtol=1e-7, atol=1e-14)
    np.testing.assert_allclose(two["kept"]["P_next"], one["kept"]["P_next"], rtol=1e-7,
                               atol=1e-14)
    assert two["nll"] == pytest.approx(one["nll"], rel=1e-10)
    # the probabilities stay at the chain's stationary ones: the modes predict alike
    np.testing.assert_allclose(two["contact_probability"], 0.02 / 0.52, rtol=1e-9)


@pytest.mark.parametrize("halves", [0, 2, 3], ids=["step", "halves", "halves and noise"])
def test_the_record_loop_in_c_is_the_python_filter(pendulum, halves):
    """The C loop over the step, over its update and prediction generated apart
    (force_observer_update, force_observer_predict), and with the contact mode's noise from
    the free mode's (force_observer_mode_noise), is the Python filter over the step."""
    gen, z, tau, _ = pendulum
    z = z.copy()
    z[400] = np.nan                                       # a lost reading, in both
    step = gen.fast("force_observer_step")
    kw = {"dt": 1e-3, "theta": gen.theta_nominal, "levels": LEVELS,
          "modes": Modes(0.1, 8.0, 0.3, 0.01), "keep": True}
    python = run_imm(step, z, tau, engine="python", **kw)
    assert (step_halves(gen) is not None) == gen.compiled
    assert gen.compiled and len(step_halves(gen)) == 3
    c = run_imm(step, z, tau, engine="c", halves=step_halves(gen)[:halves] or None, **kw)
    assert c["nll"] == pytest.approx(python["nll"], rel=1e-12)
    # a probability is a logistic of the modes' log-likelihood difference, which reaches
    # hundreds at the step: the two sums' rounding (LAPACK's against the C loop's), 1e-16 of
    # that, moves it by ~1e-12 there
    np.testing.assert_allclose(c["contact_probability"], python["contact_probability"],
                               rtol=0, atol=1e-10)
    for key, value in python["kept"].items():
        scale = np.abs(value).max()
        np.testing.assert_allclose(c["kept"][key], value, rtol=0, atol=1e-11 * scale,
                                   err_msg=key)


def test_the_noise_of_a_change_of_sigma_f_is_the_predictions_difference(pendulum):
    """Q is linear in σ_f²: the contact mode's Q is the free mode's plus the generated noise
    of the change, at the same Φ, whichever sign the change has."""
    gen, z, tau, _ = pendulum
    predict, noise = gen.force_observer_predict, gen.force_observer_mode_noise
    x = np.array([0.3, -0.2, 0.5, 1.0, 2.0, -1.0])
    fixed = {"tau": np.array([0.1, -0.3]), "dt": 1e-3, "sigma_w": 1e-2 * np.eye(2),
             "sigma_a": 1e-3, "rate": np.zeros(2), "coulomb": np.zeros(2), "v_eps": 0.01,
             "theta": gen.theta_nominal}
    low, high = np.array([0.05, 0.2]), np.array([3.0, 0.1])
    out = [{k: np.asarray(v) for k, v in predict(x_post=x, sigma_f=s, **fixed).items()}
           for s in (low, high)]
    np.testing.assert_array_equal(out[0]["Phi"], out[1]["Phi"])
    delta = np.asarray(noise(Phi=out[0]["Phi"], dt=1e-3,
                             variance=high ** 2 - low ** 2)["Q_delta"])
    np.testing.assert_allclose(out[0]["Q"] + delta, out[1]["Q"], rtol=0,
                               atol=1e-14 * np.abs(out[1]["Q"]).max())
    assert np.abs(out[1]["Q"] - out[0]["Q"]).max() > 1e3 * 1e-14 * np.abs(out[1]["Q"]).max()


def test_a_lost_reading_leaves_the_mode_probabilities_to_the_chain(pendulum):
    gen, z, tau, _ = pendulum
    z = z[:300].copy()
    z[200] = np.nan
    run = run_imm(gen.fast("force_observer_step"), z, tau[:300], dt=1e-3,
                  theta=gen.theta_nominal, levels=LEVELS, modes=Modes(0.3, 3.0, 0.5, 0.02))
    assert np.isfinite(run["nll"]) and np.all(np.isfinite(run["tau_ext"]))
    p = Modes(0.3, 3.0, 0.5, 0.02).transitions(1e-3)
    before = np.array([1 - run["contact_probability"][199], run["contact_probability"][199]])
    assert run["contact_probability"][200] == pytest.approx((before @ p)[1], rel=1e-12)


def test_the_mixture_and_the_chain():
    rng = np.random.default_rng(1)
    means = [rng.standard_normal(4) for _ in range(2)]
    covs = [(lambda a: a @ a.T)(rng.standard_normal((4, 4))) for _ in range(2)]
    w = np.array([0.3, 0.7])
    mean, cov = _mixture(w, means, covs)
    direct = sum(wi * (P + np.outer(x - mean, x - mean)) for wi, x, P in zip(w, means, covs))
    np.testing.assert_allclose(mean, w[0] * means[0] + w[1] * means[1])
    np.testing.assert_allclose(cov, direct, rtol=1e-12)
    modes = Modes(0.2, 5.0, free_dwell_s=0.4, contact_dwell_s=0.01)
    p = modes.transitions(1e-3)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    np.testing.assert_allclose(modes.stationary() @ p, modes.stationary(), rtol=1e-12)


@pytest.fixture(scope="module")
def imm_result(record_file, tmp_path_factory):  # noqa: F811
    out = tmp_path_factory.mktemp("force-imm")
    proc = run_itogen("force", "--urdf", PENDULUM, "--data", record_file, "--sigma-q", SIGMA_Q,
                      "--imm", "--out", out, "--json", cwd=out, timeout=900)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout), out


def test_the_fitted_modes_raise_the_likelihood_and_split_free_from_contact(imm_result):
    summary, out = imm_result
    modes = summary["levels"]["modes"]
    assert modes["log_likelihood_gain"] > 0
    assert modes["free_scale"] < 1 < modes["contact_scale"]
    with open(out / "force.csv") as fh:
        rows = list(csv.DictReader(fh))
    mu = np.array([float(r["contact_probability"]) for r in rows])
    t = np.array([float(r["t"]) for r in rows])
    # the contact mode at the step (0.5 s), not before it
    assert mu[(t > 0.5) & (t < 0.52)].max() > 0.5
    assert mu[(t > 0.2) & (t < 0.5)].mean() < 0.2


def test_the_modes_beat_one_mode_at_the_step(imm_result, record_file, tmp_path):  # noqa: F811
    """The same record without ``--imm``: the two-mode filter's error in contact is lower."""
    proc = run_itogen("force", "--urdf", PENDULUM, "--data", record_file, "--sigma-q", SIGMA_Q,
                      "--lag", "0", "--json", cwd=tmp_path, timeout=900)
    one = json.loads(proc.stdout)["errors"]["ekf"]
    two = imm_result[0]["errors"]["ekf"]
    assert two["relative_rms_contact"] < one["relative_rms_contact"]


def _stream(obs, path):
    with open(path, newline="") as f:
        rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
    found = [obs.step(r["t"], [r["q_1"], r["q_2"]], [r["tau_1"], r["tau_2"]]) for r in rows]
    return sum(e is None for e in found), [e for e in found if e is not None] + obs.finish()


def _columns(out, prefix):
    with open(out / "force.csv") as fh:
        rows = list(csv.DictReader(fh))
    return [np.array([[float(r[f"{prefix}_{kind}_{j}"]) for j in (1, 2)] for r in rows])
            for kind in ("tau", "sigma")], [float(r["contact"]) for r in rows]


@pytest.mark.parametrize("engine", ["c", "python"])
def test_the_stream_is_the_batch_online_columns(imm_result, record_file, engine):  # noqa: F811
    """``itogen.force_observer`` at the levels of an ``--imm`` run: the same two-mode filter
    and fixed lag, sample by sample (force.csv's 10 significant digits). In C the lag is the
    RTS recursion unrolled forwards, from Python run back over the window: the same numbers."""
    import itogen

    obs = itogen.force_observer(PENDULUM, levels=imm_result[1] / "force.json", engine=engine)
    assert obs.engine == engine
    held, found = _stream(obs, record_file)
    (tau, sigma), contact = _columns(imm_result[1], "online")
    assert held == obs.lag == 20
    assert [e.sample for e in found] == list(range(len(tau)))
    np.testing.assert_allclose([e.tau_ext for e in found], tau, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose([e.sigma for e in found], sigma, rtol=1e-9, atol=0)
    assert [float(e.contact) for e in found] == contact
    obs = itogen.force_observer(PENDULUM, levels=imm_result[1] / "force.json", lag=0,
                                engine=engine)
    (tau, sigma), _ = _columns(imm_result[1], "ekf")
    held, found = _stream(obs, record_file)
    assert held == 0
    np.testing.assert_allclose([e.tau_ext for e in found], tau, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose([e.sigma for e in found], sigma, rtol=1e-9, atol=0)


@pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None,
                    reason="needs cc and make")
def test_the_c_example_of_two_modes_writes_the_online_columns(imm_result, record_file,  # noqa: F811
                                                              tmp_path):
    """``itogen c-example --force`` at the levels of an ``--imm`` run: its program runs the
    two modes, and ``make check`` passes against Python's online columns."""
    from tests.control.test_c_example import make

    proc = run_itogen("c-example", "--force", "--urdf", PENDULUM, "--levels",
                      imm_result[1] / "force.json", "--data", record_file, "--out",
                      tmp_path / "example", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "itogen_force_stream_modes" in (tmp_path / "example" / "force_levels.h").read_text()
    check = make(tmp_path / "example", "check")
    assert check.returncode == 0, check.stdout + check.stderr
    run = subprocess.run([str(tmp_path / "example" / "force_observer"), str(record_file)],
                         capture_output=True, text=True, timeout=120)
    rows = np.array(list(csv.reader(run.stdout.splitlines()))[1:], float)
    (tau, _), contact = _columns(imm_result[1], "online")
    np.testing.assert_allclose(rows[:, 1:-1:2], tau, rtol=1e-9, atol=1e-9)
    assert rows[:, -1].tolist() == contact


def test_a_contact_links_two_modes_in_c_are_the_python_filter(pendulum):
    """The contact link's step stores Φ sparse: the C loop scatters it as the fast call does."""
    from itogen.runtime.core.urdf import contact_link_library
    from itogen.runtime.force.contact_link import ContactLink

    gen, z, tau, _ = pendulum
    link = ContactLink("link2", (0.1, 0.0, 0.0), str(contact_link_library(PENDULUM, "link2")))
    step, _ = link.steps(0)
    assert any(nz is not None for nz in step.out_nonzeros)
    levels = NoiseLevels(sigma_q=SIGMA_Q, sigma_w=1e-4, sigma_f=(0.5, 0.5, 0.5),
                         sigma_f0=(1.0, 1.0, 1.0, 0.0, 0.0), sigma_m=0.05)
    kw = {"dt": 1e-3, "theta": gen.theta_nominal, "levels": levels, "keep": True,
          "modes": Modes(0.1, 8.0, 0.3, 0.01), "extra": {"point": np.array([0.1, 0.0, 0.0])}}
    python = run_imm(step, z[:400], tau[:400], engine="python", **kw)
    c = run_imm(step, z[:400], tau[:400], engine="c", **kw)
    assert c["nll"] == pytest.approx(python["nll"], rel=1e-12)
    for key, value in python["kept"].items():
        np.testing.assert_allclose(c["kept"][key], value, rtol=0,
                                   atol=1e-11 * np.abs(value).max(), err_msg=key)


def test_two_modes_with_a_contact_link_are_refused_in_one_line(record_file, tmp_path):  # noqa: F811
    proc = run_itogen("force", "--urdf", PENDULUM, "--data", record_file, "--imm",
                      "--contact-link", "link2", cwd=tmp_path)
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--contact-link" in lines[0], proc.stderr
