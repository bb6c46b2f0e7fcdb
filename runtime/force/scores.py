"""An estimate of τ_ext scored against a record's truth: what ``itogen force`` reports for each
estimator and for each lag of the online estimate."""

from __future__ import annotations

import numpy as np


def scores(estimate, sigma, truth) -> dict:
    """``rms_false_force_free``: the RMS estimate [N·m] where the truth is 0 (None if it never
    is); ``relative_rms_contact``: the RMS error in contact over the truth's RMS there (only
    where there is contact); ``coverage_2sigma``: the share of samples within 2σ (only with a
    σ). Samples along the first axis."""
    contact = np.linalg.norm(truth, axis=1) > 1e-9
    err = estimate - truth
    out = {"rms_false_force_free": (float(np.sqrt(np.mean(err[~contact] ** 2)))
                                    if (~contact).any() else None)}
    if contact.any():
        out["relative_rms_contact"] = float(np.sqrt(np.mean(err[contact] ** 2))
                                            / np.sqrt(np.mean(truth[contact] ** 2)))
    if sigma is not None:
        out["coverage_2sigma"] = float(np.mean(np.abs(err) <= 2 * sigma))
    return out
