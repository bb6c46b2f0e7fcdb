"""What ``itogen identify`` finds, and how well it predicts the validation record's torque."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from itogen.runtime.identification.least_squares import Filtered


@dataclass
class Identified:
    """What ``identify`` found: the standard parameters ``p`` (π then φ), the base values and
    their σ (None where the method gives none), the figures of the JSON, the validation
    record's ``series`` (:func:`validation_series`) and, with ``--payload``, the payload's
    own base parameters."""

    method: str
    p: np.ndarray
    base: np.ndarray
    base_sigma: list
    summary: dict = field(default_factory=dict)
    validation: dict = field(default_factory=dict)
    series: dict = field(default_factory=dict)
    payload: dict | None = None


def prediction_error(model, F: Filtered, p) -> dict:
    """RMS of the measured (low-passed) τ less W p on a filtered record, per joint [N·m],
    and relative to the measured torque's RMS."""
    e = F.tau - model.torque(F.q, F.qd, F.qdd, p)
    rms = np.sqrt(np.mean(e ** 2, axis=0))
    scale = np.sqrt(np.mean(F.tau ** 2, axis=0))
    return {"rms_Nm": rms.tolist(), "relative": (rms / np.maximum(scale, 1e-12)).tolist(),
            "relative_overall": float(np.linalg.norm(e) / max(np.linalg.norm(F.tau), 1e-300))}


def validation_series(model, V: Filtered, p, cov) -> dict:
    """Measured and predicted τ on the validation record, and the prediction's 1σ from the
    base parameters' covariance ``cov``: √diag(W_b Cov W_bᵀ) sample by sample."""
    W_b = model.stacked(V.q, V.qd, V.qdd)[:, list(model.base.independent)]
    band = np.sqrt(np.clip(np.einsum("ki,ij,kj->k", W_b, cov, W_b), 0, None)).reshape(
        -1, model.n)
    return {"t": V.t, "measured": V.tau, "predicted": model.torque(V.q, V.qd, V.qdd, p),
            "input": model.torque(V.q, V.qd, V.qdd), "band": band}
