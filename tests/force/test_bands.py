"""The σ bands' model-error floor: the median's rule over a record, and the second pass over the
samples the test finds free, which holds 95 % of a heavy-tailed error within 2σ where the
median's rule does not."""

from __future__ import annotations

import numpy as np

from itogen.runtime.force.bands import FREE_COVER, calibrated_bands, model_error_floor


def _sticking(samples: int, seed: int = 0):
    """τ̂ of one joint in free motion: mostly the filter's small error, a fifth of the time a
    sticking friction's torque of up to 0.3 N·m (not Gaussian), and its small covariance."""
    rng = np.random.default_rng(seed)
    tau = 0.01 * rng.standard_normal(samples)
    stuck = rng.random(samples) < 0.2
    tau[stuck] += rng.uniform(-0.3, 0.3, stuck.sum())
    return tau[:, None], np.full((samples, 1, 1), 0.01 ** 2)


def test_the_free_samples_floor_holds_their_cover_where_the_median_does_not():
    tau, cov = _sticking(20000)
    within = {}
    for name, free in (("median", None), ("free", np.ones(len(tau), bool))):
        floor = model_error_floor(tau, cov, free)
        sigma = np.sqrt(cov[:, 0, 0] + floor[0] ** 2)
        within[name] = np.mean(np.abs(tau[:, 0]) <= 2 * sigma)
    assert within["median"] < 0.9
    assert abs(within["free"] - FREE_COVER) < 0.01


def test_the_second_pass_leaves_out_the_contact():
    """A record with a contact: the second pass's floor comes from the free samples only, as if
    the contact were not there (the test past the declared friction of 0.3 N·m)."""
    tau, cov = _sticking(6000, seed=1)
    free_only = model_error_floor(tau, cov, np.ones(len(tau), bool))
    tau[2000:3000] += 5.0                                  # a push on the joint
    floors, covs, flags, free = calibrated_bands(
        {"ekf": (tau, cov), "smoother": (tau, cov), "online": (tau, cov)}, dt=1e-3,
        alpha=1e-3, part=slice(None), dead_zone=np.array([0.3]))
    assert flags["online"][2000:3000].all()
    assert not free[1950:3050].any() and free[:1900].all()
    np.testing.assert_allclose(floors["online"], free_only, rtol=0.05)
    np.testing.assert_allclose(covs["online"][:, 0, 0], cov[:, 0, 0] + floors["online"][0] ** 2)


def test_too_few_free_samples_keep_the_medians_rule():
    tau, cov = _sticking(1000, seed=2)
    tau += 5.0                                             # in contact throughout
    floors, _, _, free = calibrated_bands({"online": (tau, cov)}, dt=1e-3, alpha=1e-3,
                                          part=slice(None), dead_zone=None)
    assert free is None
    np.testing.assert_array_equal(floors["online"], model_error_floor(tau, cov))
