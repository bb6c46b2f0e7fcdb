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


#: The estimators of force.csv, in column order: the EKF (lag 0), the smoother, the momentum
#: observers, and the online estimate at ``--lag`` (:mod:`runtime.force.online`).
ESTIMATORS = ("ekf", "smoother", "mo_ekf", "mo_diff", "online")


def ratios_to_mo(errors: dict) -> dict:
    """Each stochastic estimate's contact error and free-motion false force over the momentum
    observer's on differenced encoders (the field's practice): below 1 is better."""
    base = errors["mo_diff"]
    out = {}
    for name in ("ekf", "smoother", "online"):
        entry = {}
        for key in ("relative_rms_contact", "rms_false_force_free"):
            if errors[name].get(key) is not None and base.get(key):
                entry[key] = errors[name][key] / base[key]
        out[name] = entry
    return out


def estimator_errors(series, truth, flags) -> dict:
    """Against the record's truth: RMS error in contact (relative to the truth's RMS there) and
    the RMS false force in free motion, per estimator; the 2σ coverage where it has a σ; the
    χ² detector's (``flags``: per estimator, contact or not per sample) false alarms in free
    motion and detection delay."""
    t = series["t"]
    contact = np.linalg.norm(truth, axis=1) > 1e-9
    out = {name: scores(*series[name], truth) for name in ESTIMATORS}
    for name, found in flags.items():
        entry = out[name]
        entry["false_alarm_rate_free"] = (float(np.mean(found[~contact])) if (~contact).any()
                                          else None)
        starts = np.flatnonzero(np.diff(np.r_[0, contact.astype(int)]) == 1)
        delays = []
        for a in starts:
            hit = np.flatnonzero(found[a:])
            delays.append(float(t[a + hit[0]] - t[a]) if hit.size else None)
        entry["detection_delay_s"] = delays
    return out
