"""``--method ml``'s likelihood on the double pendulum's records: what its gradient rests on,
its threads, and the model it filters with (no external torque)."""

from __future__ import annotations

import numpy as np


def test_the_likelihood_sees_the_parameters_only_through_the_base_parameters(case):
    """What ml's gradient rests on: −log L does not move along the null space of the base
    parameters (a dependent column and the independent ones it folds into), while the same
    step along a base parameter moves it; and −log L spread over threads, each with its own
    compiled likelihood, is −log L one point at a time, in order, with θ found on the
    calling thread (two threads' CasADi DM work at once corrupted the heap)."""
    import threading
    from dataclasses import replace

    from itogen.runtime.identification.likelihood import (
        START,
        FilterModel,
        likelihoods,
        negative_log_likelihood,
    )

    cad, rec = case["cad"], case["rec_record"]
    base = cad.base
    assert base.dependent
    j = 0
    null = np.zeros(len(cad.prior))
    null[base.dependent[j]] = 1.0
    null[list(base.independent)] = -base.beta[:, j]
    along = np.zeros(len(cad.prior))
    along[base.independent[int(np.argmax(np.abs(base.beta[:, j])))]] = np.linalg.norm(null)
    h = 1e-3 * cad.prior[0]
    serial = FilterModel.of(case["gen"], cad, threads=1)
    threaded = FilterModel.of(case["gen"], cad, threads=2)
    assert not serial.spares and len(threaded.spares) == 1

    points = [cad.prior, cad.prior + h * null, cad.prior + h * along]
    one_by_one = [negative_log_likelihood(serial, p, rec.q, rec.tau, rec.dt, START)
                  for p in points]
    assert likelihoods(threaded, points, rec.q, rec.tau, rec.dt, START) == one_by_one
    # θ (CasADi DM work, not thread-safe) is found on the calling thread only
    seen = []

    def theta_of(p):
        seen.append(threading.get_ident())
        return threaded.theta_of(p)

    likelihoods(replace(threaded, theta_of=theta_of), points, rec.q, rec.tau, rec.dt, START)
    assert seen == [threading.get_ident()] * len(points)
    at, off_null, off_base = one_by_one
    assert abs(off_null - at) < 1e-6 * abs(off_base - at)


def test_mls_filter_has_no_external_torque_so_a_constant_torque_shows(case):
    """ml's filter has no τ_ext (σ_f = σ_f0 = 0): a constant torque the model lacks is the
    parameters' to explain. A constant 1 % of joint 1's torque range raises −log L by far
    more through it than through ``force``'s filter, whose τ_ext states take it up."""
    from dataclasses import replace

    from itogen.runtime.identification.likelihood import (
        START,
        FilterModel,
        negative_log_likelihood,
    )

    cad, rec = case["cad"], case["rec_record"]
    assert START.sigma_f == START.sigma_f0 == 0
    fm = FilterModel.of(case["gen"], cad, threads=1)
    shifted = rec.tau.copy()
    shifted[:, 0] += 0.01 * np.ptp(rec.tau[:, 0])

    def rise(levels):
        return (negative_log_likelihood(fm, cad.prior, rec.q, shifted, rec.dt, levels)
                - negative_log_likelihood(fm, cad.prior, rec.q, rec.tau, rec.dt, levels))

    with_states = replace(START, sigma_f=1e-6, sigma_f0=1.0)
    assert rise(START) > 100 * abs(rise(with_states))
