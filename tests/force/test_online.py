"""The online estimate: the fixed-lag smoother against the fixed-interval one on a linear
Kalman filter's run (no generated code), and ``--lag``'s parsing."""

from __future__ import annotations

import numpy as np
import pytest

from itogen.runtime.core.errors import ItogenError
from itogen.runtime.force.online import lag_samples, parse_lag
from itogen.runtime.force.smoother import fixed_lag, rts
from itogen.runtime.force.streaming import LagBuffer


def kalman_run(samples: int = 60, m: int = 3, seed: int = 0):
    """A Kalman filter over a random stable linear system observed in its first state: the
    arrays :func:`rts` takes (row k's prediction is of sample k + 1)."""
    rng = np.random.default_rng(seed)
    Phi = np.eye(m) + 0.05 * rng.standard_normal((m, m))
    Q, R, H = 0.01 * np.eye(m), np.array([[0.1]]), np.eye(1, m)
    x, truth = np.zeros(m), rng.standard_normal(m)
    P = np.eye(m)
    out = {key: [] for key in ("x_post", "P_post", "x_prior", "P_prior", "Phi", "z")}
    for _ in range(samples):
        z = H @ truth + np.sqrt(R[0, 0]) * rng.standard_normal(1)
        out["z"].append(z)
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        x, P = x + K @ (z - H @ x), (np.eye(m) - K @ H) @ P
        out["x_post"].append(x)
        out["P_post"].append(P)
        x, P = Phi @ x, Phi @ P @ Phi.T + Q
        out["x_prior"].append(x)
        out["P_prior"].append(P)
        out["Phi"].append(Phi)
        truth = Phi @ truth + rng.multivariate_normal(np.zeros(m), Q)
    return {key: np.array(v) for key, v in out.items()}


def test_the_fixed_lag_estimate_is_the_smoother_of_the_record_cut_at_t_plus_lag():
    run = kalman_run()
    args = [run[key] for key in ("x_post", "P_post", "x_prior", "P_prior", "Phi")]
    for lag in (1, 5, 20):
        x, P = fixed_lag(*args, lag)
        for k in (0, 10, 39, 50, 59):
            end = min(k + lag, len(x) - 1) + 1
            x_cut, P_cut = rts(*[a[:end] for a in args])
            np.testing.assert_allclose(x[k], x_cut[k], rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(P[k], P_cut[k], rtol=1e-10, atol=1e-12)


def test_lag_zero_is_the_filter_and_a_long_lag_the_full_smoother():
    run = kalman_run()
    args = [run[key] for key in ("x_post", "P_post", "x_prior", "P_prior", "Phi")]
    x0, P0 = fixed_lag(*args, 0)
    np.testing.assert_array_equal(x0, run["x_post"])
    np.testing.assert_array_equal(P0, run["P_post"])
    x_s, P_s = rts(*args)
    x_long, P_long = fixed_lag(*args, 10_000)
    np.testing.assert_allclose(x_long, x_s, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(P_long, P_s, rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="lag"):
        fixed_lag(*args, -1)


@pytest.mark.parametrize("lag", [1, 4, 25])
def test_the_lag_buffer_streams_the_fixed_lag_estimates(lag):
    """Sample by sample, the augmented filter gives each sample's estimate lag samples later
    (the record's last ones at its end) as the backward recursion does, to rounding."""
    run, m, kept = kalman_run(), 3, slice(1, None)
    args = [run[key] for key in ("x_post", "P_post", "x_prior", "P_prior", "Phi")]
    x, P = fixed_lag(*args, lag)
    buffer, found = LagBuffer(m, 1, kept, lag), []
    for k in range(len(run["z"])):
        if k == 0:
            out = buffer.push(run["x_post"][0], run["P_post"][0])
        else:
            prior, P_prior = run["x_prior"][k - 1], run["P_prior"][k - 1]
            out = buffer.push(run["x_post"][k], run["P_post"][k], run["Phi"][k - 1], P_prior,
                              run["z"][k] - prior[:1], P_prior[:1, :1] + 0.1)
        assert (out is None) == (k < lag)
        found += [] if out is None else [out]
    found += buffer.drain()
    assert [sample for sample, _, _ in found] == list(range(len(run["z"])))
    for sample, a, cov in found:
        np.testing.assert_allclose(a, x[sample, kept], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(cov, P[sample, kept, kept], rtol=1e-9, atol=1e-12)
    assert buffer.drain() == []


def test_a_skipped_measurement_only_propagates_the_lagged_samples():
    run = kalman_run(samples=10)
    buffer = LagBuffer(3, 1, slice(0, None), 3)
    buffer.push(run["x_post"][0], run["P_post"][0])
    before = (buffer.a.copy(), buffer.P.copy())
    Phi = run["Phi"][0]
    buffer.push(run["x_prior"][0], run["P_prior"][0], Phi, run["P_prior"][0], np.full(1, np.nan),
                np.full((1, 1), np.nan), skipped=True)
    np.testing.assert_array_equal(buffer.a[0], before[0][0])
    np.testing.assert_array_equal(buffer.P[0], before[1][0])
    np.testing.assert_allclose(buffer.X[:3], run["P_post"][0] @ Phi.T)


@pytest.mark.parametrize(("text", "seconds"), [("20ms", 0.02), ("20 ms", 0.02), ("0.02s", 0.02),
                                               ("0.02", 0.02), ("0", 0.0), ("5e-3", 0.005)])
def test_a_lag_is_read_as_a_duration(text, seconds):
    assert parse_lag(text) == pytest.approx(seconds, rel=1e-12)
    assert lag_samples(parse_lag(text), 1e-3) == round(seconds * 1000)


@pytest.mark.parametrize("text", ["-20ms", "20 min", "soon", "", "1e"])
def test_a_lag_that_is_not_a_duration_is_refused(text):
    with pytest.raises(ItogenError, match="duration"):
        parse_lag(text)
