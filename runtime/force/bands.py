"""The σ bands of the force estimates: the model's error in free motion, which the filter's
covariance does not know of, estimated from the record and added to each band, and the χ²
contact test with those bands."""

from __future__ import annotations

import numpy as np

from itogen.runtime.force.online import chi2_contact


def model_error_floor(tau_ext, cov, free=None) -> np.ndarray:
    """σ_m per joint [N·m]: the torque the model does not explain in free motion — dry friction
    that holds a joint at a reversal where the smooth tanh lets go, an integrator's or an
    inertia's error — which the filter follows as τ_ext and its covariance does not know of.

    In free motion τ̂_i = ε + m, the filter's error ε ~ N(0, Σ_ii) and the model's m. Without
    ``free``: σ_m² is the robust variance of τ̂_i over the record, (1.4826 · median |τ̂_i −
    median τ̂_i|)², less the median Σ_ii (0 where that is larger); the median ignores the
    contact as long as the arm is free for most of the record. With ``free`` (a mask of the
    samples known free): the σ_m that puts :data:`FREE_COVER` of them within 2σ, σ_m² =
    (q/2)² − median Σ_ii, q the quantile of |τ̂_i| there: a sticking friction's torque is not
    Gaussian, and the median's variance misses its tail. Either way the record calibrates the
    band as one would calibrate a detector's threshold on a free-motion run."""
    variance = np.median(np.diagonal(cov, axis1=1, axis2=2), axis=0)
    if free is None:
        centred = tau_ext - np.median(tau_ext, axis=0)
        spread = (1.4826 * np.median(np.abs(centred), axis=0)) ** 2
        return np.sqrt(np.clip(spread - variance, 0, None))
    variance = np.median(np.diagonal(cov[free], axis1=1, axis2=2), axis=0)
    q = np.quantile(np.abs(tau_ext[free]), FREE_COVER, axis=0)
    return np.sqrt(np.clip((q / 2) ** 2 - variance, 0, None))


#: The share of the free samples the σ band is made to hold within 2σ (a Gaussian's 0.954).
FREE_COVER = 0.95
#: How far [s] from each contact the test found a sample must be to count as free: the
#: online estimate sees 20 ms ahead and the smoother the whole record, so a step's estimate
#: spreads over tens of ms about it.
FREE_MARGIN_S = 0.05
#: Fewer free samples than this and the floor keeps the median's rule.
FREE_SAMPLES = 200


def calibrated_bands(estimates: dict, *, dt: float, alpha: float, part, dead_zone):
    """The model-error floor, covariance (floor included) and contact flags of each estimate
    (name → (τ̂, cov)), in two passes: the floors by the median's rule and the χ² test with
    them; then the floors again from the samples that test finds free, at least
    :data:`FREE_MARGIN_S` from a contact (:func:`model_error_floor`), and the test again.
    ``part``: the components the test is on; ``dead_zone``: its friction dead zone. Returns
    (floors, covariances, flags, the free mask of the second pass or None)."""
    free, margin = None, int(round(FREE_MARGIN_S / dt))
    for _ in range(2):
        floors = {name: model_error_floor(tau, cov, free) for name, (tau, cov) in
                  estimates.items()}
        covs = {name: cov + np.diag(floors[name] ** 2) for name, (_, cov) in estimates.items()}
        flags = {name: chi2_contact(tau[:, part], covs[name][:, part, part], alpha=alpha,
                                    dead_zone=dead_zone)[0]
                 for name, (tau, _) in estimates.items()}
        found = np.convolve(flags["online"].astype(float), np.ones(2 * margin + 1), "same")
        free = found == 0
        if free.sum() < FREE_SAMPLES:
            free = None
            break
    return floors, covs, flags, free
