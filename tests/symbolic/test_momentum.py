"""The discrete momentum observer (symbolic/force/momentum_observer.py) on a record whose external
torque is known: a URDF arm integrated finely under a commanded torque and a τ_ext that steps."""

from __future__ import annotations

import numpy as np
import pytest

from tests.symbolic.force_records import DT, run_momentum_observer, stepped_record


@pytest.fixture(scope="module")
def record():
    return stepped_record()


@pytest.mark.parametrize("K_O", [25.0, 100.0])
def test_residual_follows_the_external_torque(record, K_O):
    """r is τ_ext through the filter 1/(1 + s/K_O): after 5/K_O it matches the step to what
    forward Euler leaves (O(Δ)), and before the step it reads 0 (no false force)."""
    ws, t, q, qd, tau, ext = record
    r = run_momentum_observer(ws, q, qd, tau, K_O)
    free = t < 0.5
    # No false force: O(Δ²) of the trapezoid, 1.9e-5 N·m here (forward Euler: 4e-3).
    assert np.abs(r[free]).max() < 1e-4, np.abs(r[free]).max()
    # The discrete filter r_k = (1 − K_O Δ) r_{k−1} + K_O Δ τ̄_ext of the same τ_ext (trapezoid
    # mean over the sample): what the observer is, without its integration error.
    expected = np.zeros_like(ext)
    for k in range(1, t.size):
        expected[k] = ((1 - K_O * DT) * expected[k - 1]
                       + K_O * DT * 0.5 * (ext[k - 1] + ext[k]))
    # Away from the step (whose sample the trapezoid mean straddles): after 5/K_O.
    settled = t > 0.5 + 5 / K_O
    err = np.abs(r[settled] - expected[settled]).max()
    # The trapezoid's O(Δ²) error, measured 3.4e-5 (K_O = 25) and 9.8e-5 N·m (K_O = 100);
    # with forward Euler's integral the same record is 4e-3 off in free motion alone.
    assert err < 5e-4 * np.abs(ext).max(), err
