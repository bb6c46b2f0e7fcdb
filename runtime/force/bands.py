"""The σ bands of the force estimates, calibrated on the record's free motion: the model's
error there, which the filter's covariance does not know of, added to each band; the χ²
contact test with those bands; and the σ columns narrowed where the band is wider than the
error there."""

from __future__ import annotations

import numpy as np
import scipy.stats


def beyond(tau_ext, dead_zone):
    """τ̂ less what a dry friction of ``dead_zone`` (per component; None: 0) could hold: each
    component moved towards 0 by its dead zone, 0 within it."""
    if dead_zone is None:
        return tau_ext
    dead_zone = np.asarray(dead_zone, float)
    return np.sign(tau_ext) * np.maximum(np.abs(tau_ext) - dead_zone, 0)


def chi2_contact(tau_ext, cov, *, alpha: float, dead_zone=None):
    """Per sample: d = eᵀ Σ⁻¹ e above the χ²_n quantile 1 − α (contact), and d; e is τ̂
    beyond the ``dead_zone`` (:func:`beyond`)."""
    n = tau_ext.shape[1]
    e = beyond(tau_ext, dead_zone)
    d = np.einsum("ki,ki->k", e, np.linalg.solve(cov, e[..., None])[..., 0])
    return d > scipy.stats.chi2.ppf(1 - alpha, n), d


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


def narrowing(tau_ext, cov, free, *, floor=None) -> np.ndarray:
    """The scale s_i ≤ 1 of each σ column that puts :data:`FREE_COVER` of the free samples
    (a mask; None: 1 throughout) within 2 s_i √Σ_ii: q/2, q the quantile of |τ̂_i| / √Σ_ii
    there, where that is below 2; 1 elsewhere, and where the model-error ``floor`` (per
    component) was added. Never below :data:`NARROWEST`.

    A filter whose unknown's random walk stands still in free motion, and one whose unknowns
    share what the encoders see (a contact link's force and the model's error torques), keeps
    a covariance wider than its error there; a floor only widens. The χ² test keeps the
    filter's covariance (with the floor): a band that holds 95 % within 2σ says nothing of
    the tail the test's α is in."""
    k = tau_ext.shape[1]
    if free is None:
        return np.ones(k)
    sd = np.sqrt(np.diagonal(cov[free], axis1=1, axis2=2))
    ratio = np.divide(np.abs(tau_ext[free]), sd, out=np.full(sd.shape, np.inf), where=sd > 0)
    scale = np.clip(np.quantile(ratio, FREE_COVER, axis=0) / 2, NARROWEST, 1.0)
    scale = np.where(np.isfinite(scale), scale, 1.0)          # a component without a number
    return scale if floor is None else np.where(np.asarray(floor) > 0, 1.0, scale)


#: The narrowest scale :func:`narrowing` gives: a component the encoders do not inform (a
#: force along a planar arm's axis of rotation) keeps an estimate that does not move, from
#: which no band of 0 follows.
NARROWEST = 0.1


def calibrated_bands(estimates: dict, *, dt: float, alpha: float, part, dead_zone):
    """The model-error floor, covariance (floor included) and contact flags of each estimate
    (name → (τ̂, cov)), in two passes: the floors by the median's rule and the χ² test with
    them; then the floors again from the samples that test finds free, at least
    :data:`FREE_MARGIN_S` from a contact (:func:`model_error_floor`), and the test again.
    ``part``: the components the test is on; ``dead_zone``: its friction dead zone. Returns
    (floors, covariances, flags, the free mask of the second pass or None: what
    :func:`narrowing` calibrates the σ columns on)."""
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
