"""The σ bands' model-error floor: the median's rule over a record, and the second pass over the
samples the test finds free, which holds 95 % of a heavy-tailed error within 2σ where the
median's rule does not; and the narrowing of a band wider than the error in free motion."""

from __future__ import annotations

import numpy as np

from itogen.runtime.force.bands import (
    FREE_COVER,
    NARROWEST,
    calibrated_bands,
    model_error_floor,
    narrowing,
)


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
    # a floor widens the band: it is not narrowed after
    assert narrowing(tau, covs["online"], free, floor=floors["online"]).tolist() == [1.0]


def test_too_few_free_samples_keep_the_medians_rule():
    tau, cov = _sticking(1000, seed=2)
    tau += 5.0                                             # in contact throughout
    floors, _, _, free = calibrated_bands({"online": (tau, cov)}, dt=1e-3, alpha=1e-3,
                                          part=slice(None), dead_zone=None)
    assert free is None
    np.testing.assert_array_equal(floors["online"], model_error_floor(tau, cov))
    assert narrowing(tau, cov, free).tolist() == [1.0]


def test_a_band_wider_than_the_free_error_is_narrowed_to_hold_its_cover():
    """Two components whose estimate in free motion is Gaussian with σ 0.01, the filter's
    covariance 3× too wide on the first and right on the second: the first is narrowed to
    hold :data:`FREE_COVER` within 2σ, the second keeps its σ (to 1.96 / 2, a Gaussian's 95 %
    within 1.96σ)."""
    rng = np.random.default_rng(4)
    tau = 0.01 * rng.standard_normal((20000, 2))
    cov = np.tile(np.diag([0.03 ** 2, 0.01 ** 2]), (20000, 1, 1))
    scale = narrowing(tau, cov, np.ones(20000, bool))
    assert abs(scale[0] - 1.96 / 2 / 3) < 0.02 and abs(scale[1] - 1.96 / 2) < 0.02
    sigma = scale * np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    assert abs(np.mean(np.abs(tau[:, 0]) <= 2 * sigma[:, 0]) - FREE_COVER) < 0.01


def test_an_estimate_that_does_not_move_is_not_narrowed_to_nothing():
    """A component the encoders do not inform (0 throughout, its σ large): the narrowest
    scale, not 0."""
    scale = narrowing(np.zeros((1000, 1)), np.full((1000, 1, 1), 4.0), np.ones(1000, bool))
    assert scale.tolist() == [NARROWEST]


def test_a_component_without_a_number_keeps_its_band():
    """A free sample whose estimate is not a number (a filter that diverged there) leaves the
    band of its component as it is, not NaN."""
    tau = 0.01 * np.random.default_rng(6).standard_normal((1000, 2))
    tau[500, 1] = np.nan
    scale = narrowing(tau, np.tile(np.diag([0.03 ** 2, 0.03 ** 2]), (1000, 1, 1)),
                      np.ones(1000, bool))
    assert scale[0] < 0.5 and scale[1] == 1.0
