"""Velocity signals from encoder positions (thesis §4.4 (i)), the chatter and transient metrics,
and the Chapter 4 figures' handling of diverged runs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

import itogen
from itogen.runtime.control.plots import (
    divergence_time,
    plot_run,
    plot_velocity_signals,
    run_figure_paths,
)
from itogen.runtime.control.report import _crossings, _table_4_3
from itogen.runtime.control.simulate import DIVERGED_Q, TRANSIENT_S, Run, chatter, metrics, run_seed
from itogen.runtime.control.velocity import (
    SIGNALS,
    backward_difference,
    lowpass_velocity,
    velocity_errors,
    velocity_signals,
)
from itogen.runtime.core.scenario import load_scenario

DT = 1e-3
WC, ZC = 2 * np.pi * 50, 0.9


def synthetic_run(K=2000, n=2, noise=0.0, seed=0):
    """A run whose true motion is q = sin(t) per joint, measured with ``noise``."""
    rng = np.random.default_rng(seed)
    t = np.arange(K) * DT
    q = np.vstack([np.sin(t + j) for j in range(n)])
    qd = np.vstack([np.cos(t + j) for j in range(n)])
    x = np.vstack([q, qd])
    z = q + noise * rng.standard_normal(q.shape)
    zeros = np.zeros((n * n, K))
    return Run(t=t, x=x, x_d=x.copy(), x_hat=x.copy(), tau=np.zeros((n, K)), Kp=zeros,
               Kd=zeros.copy(), status=np.zeros(K), z=z, qddot_d=-q)


def test_backward_difference_is_exact_on_a_ramp():
    q = np.vstack([3.0 * np.arange(10) * DT, -np.arange(10) * DT])
    assert np.allclose(backward_difference(q, DT), [[3.0] * 10, [-1.0] * 10])


def test_lowpass_matches_its_transfer_function_and_starts_at_rest():
    """At rest on a constant it outputs zero; on a ramp it settles to the slope (DC gain of
    ω² s/(s² + 2ζωs + ω²) · 1/s² is the slope); it is the same filter as scipy's bilinear."""
    from scipy.signal import bilinear

    const = np.full((1, 500), 0.7)
    assert np.allclose(lowpass_velocity(const, DT, WC, ZC), 0.0, atol=1e-12)
    ramp = 2.5 * np.arange(2000)[None] * DT
    assert abs(lowpass_velocity(ramp, DT, WC, ZC)[0, -1] - 2.5) < 1e-9
    b, a = bilinear([WC**2, 0], [1, 2 * ZC * WC, WC**2], fs=1 / DT)
    u = np.random.default_rng(1).standard_normal(300)
    assert np.allclose(lowpass_velocity(u[None], DT, WC, ZC)[0] - lfilter(b, a, u - u[0]), 0.0,
                       atol=1e-9)


def test_velocity_errors_of_a_noise_free_run():
    """Without noise the EKF (here: the truth) has zero error; differencing has the O(Δ)
    error of a backward difference of sin, q̈Δ/2 ≤ 5e-4 rad/s."""
    errors = velocity_errors(synthetic_run(), DT, WC, ZC)
    assert set(errors) == set(SIGNALS)
    assert np.allclose(errors["ekf"]["rms_steady"], 0.0)
    assert 1e-5 < max(errors["encoder_difference"]["peak_steady"]) < 5.1e-4


def test_differencing_noise_grows_as_sqrt2_sigma_over_dt():
    """White encoder noise σ: the backward difference's error has RMS √2 σ/Δ."""
    sigma = 1e-4
    errors = velocity_errors(synthetic_run(K=20_000, noise=sigma), DT, WC, ZC)
    rms = np.array(errors["encoder_difference"]["rms_steady"])
    assert np.allclose(rms, np.sqrt(2) * sigma / DT, rtol=0.03)
    assert np.all(np.array(errors["encoder_lowpass"]["rms_steady"]) < rms / 3)


def test_chatter_is_the_rms_sample_to_sample_change():
    series = np.array([[0.0, 1.0, 0.0, 1.0], [0.0, 0.0, 0.0, 3.0]])
    assert np.allclose(chatter(series), [1.0, np.sqrt(3.0)])


def test_metrics_split_transient_and_steady_and_measure_gain_chatter():
    run = synthetic_run(K=1000)
    run.x = run.x.copy()
    run.x[0, run.t < TRANSIENT_S] += 0.01            # an error only in the transient
    run.Kp[0] = np.where(np.arange(run.t.size) % 2, 5.0, -5.0)   # switches every sample
    m = metrics(run, 2, saturated_bit=1)
    assert m["rms_position_transient"][0] == pytest.approx(0.01)
    assert m["rms_position_steady"][0] == 0.0
    assert m["chatter_gain"] == pytest.approx(10.0)
    assert np.allclose(m["chatter_torque"], 0.0)


def test_fixed_gains_do_not_chatter_and_lyapunov_gains_do():
    """The fixed law's gains are constant; the rank-one Lyapunov gain follows f's direction."""
    gen = itogen.load("phantom_omni")
    sc = load_scenario("test-a")
    sc.data["duration"] = 1.0
    bit = gen.manifest["layouts"]["status_bits"]["saturated"]
    fixed = metrics(run_seed(gen, sc, "fixed", 0), gen.n, bit)
    lyap = metrics(run_seed(gen, sc, "lyapunov", 0), gen.n, bit)
    assert fixed["chatter_gain"] == 0.0
    assert lyap["chatter_gain"] > 10.0
    assert np.all(lyap["chatter_torque"] > 5 * fixed["chatter_torque"])


def test_diverged_run_is_drawn_until_it_diverges_and_constant_gains_are_not_drawn(tmp_path):
    run = synthetic_run(K=3000)
    assert divergence_time(run) is None
    run.x = run.x.copy()
    run.x[0, 2000:] = 2 * DIVERGED_Q
    assert divergence_time(run) == pytest.approx(2.0)
    constant = plot_run(run, tmp_path, "constant", law="fixed")
    assert [p.name for p in constant] == ["constant_tracking.png", "constant_errors.png"]
    run.Kp = np.random.default_rng(0).standard_normal(run.Kp.shape)   # gains that change
    paths = plot_run(run, tmp_path, "diverged", law="thesis")
    assert [p.name for p in paths] == ["diverged_tracking.png", "diverged_errors.png",
                                       "diverged_gains.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)
    # The report names the files before they are drawn: the names are the files drawn.
    assert run_figure_paths(run, tmp_path, "diverged") == paths
    assert sorted(tmp_path.iterdir()) == sorted(constant + paths)
    sig = velocity_signals(synthetic_run(K=6000), DT, WC, ZC)
    assert plot_velocity_signals(synthetic_run(K=6000), sig, tmp_path / "v.png", "v").exists()


def test_crossings_interpolate():
    x = np.linspace(0, 3, 301)
    assert _crossings(x, (x - 1) * (x - 2), 0.0) == "1.00, 2.00"


def test_table_4_3_compares_the_model_at_the_printed_poses():
    gen = itogen.load("phantom_omni")
    data, text = _table_4_3()
    assert data["model"]["joint 3"] == pytest.approx(gen.theta_nominal[5])   # α6
    M = np.array(gen.M([0.0, np.pi], gen.theta_nominal))
    assert data["ratio"]["joint 1"] == pytest.approx(M[0, 0] / 0.0031)
    assert "joint 2 is locked" in text
