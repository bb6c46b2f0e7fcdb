"""Velocity from encoder positions: the EKF against differentiation (thesis §4.4 (i), Figs.
4.10–4.13).

The thesis claims that the EKF's velocity estimate has "no large ripples" where the derivative
of a position signal would have "sharp spikes", and the workbook's controller differentiates
the encoder through a second-order low-pass filter. For one closed-loop run this module forms,
from the same measurements z the loop saw, the velocity signals a controller could have used and
their errors against the true velocity, over the transient (t < ``TRANSIENT_S``) and the rest.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from itogen.runtime.control.simulate import TRANSIENT_S, Run
from itogen.symbolic.stochastic.observers.lowpass import lowpass_coefficients

#: name → (short label, what the velocity signal is), in drawing order (largest error first).
SIGNALS = {
    "encoder_difference": ("encoder, differenced", "backward difference of the encoder, "
                           "(z_k − z_{k−1})/Δ"),
    "estimate_difference": ("EKF q̂, differenced", "backward difference of the EKF's position "
                            "estimate (the thesis: 'we would have got sharp spikes')"),
    "encoder_lowpass": ("encoder, low-pass", "the workbook's second-order low-pass "
                        "differentiator of the encoder (ω_c = 2π·50 rad/s, ζ_c = 0.9), "
                        "started at rest"),
    "ekf": ("EKF velocity", "the EKF's velocity estimate"),
}


def backward_difference(q: np.ndarray, dt: float) -> np.ndarray:
    """(q_k − q_{k−1})/Δ per row; the first sample repeats the second."""
    v = np.diff(q, axis=1) / dt
    return np.hstack([v[:, :1], v])


def lowpass_velocity(z: np.ndarray, dt: float, omega_c: float, zeta_c: float) -> np.ndarray:
    """The workbook's low-pass differentiator applied to each row of z, at rest at z[:, 0]."""
    b0, b1, b2, a1, a2 = lowpass_coefficients(dt, omega_c, zeta_c)   # as the generated code
    b, a = np.array([b0, b1, b2], float), np.array([1.0, a1, a2], float)
    zi = np.outer(z[:, 0], [b[1] + b[2], b[2]])                # DF-II transposed, at rest
    out, _ = lfilter(b, a, z, axis=1, zi=zi)
    return out


def velocity_signals(run: Run, dt: float, omega_c: float, zeta_c: float) -> dict:
    """Each signal of :data:`SIGNALS` for one run (n × K)."""
    n = run.x.shape[0] // 2
    return {
        "encoder_difference": backward_difference(run.z, dt),
        "estimate_difference": backward_difference(run.x_hat[:n], dt),
        "encoder_lowpass": lowpass_velocity(run.z, dt, omega_c, zeta_c),
        "ekf": run.x_hat[n:],
    }


def velocity_errors(run: Run, dt: float, omega_c: float, zeta_c: float) -> dict:
    """Per signal and joint: RMS and peak |error| [rad/s] over the transient and the steady
    part, and the spike factor peak/RMS of the steady part (≈ 3–4 for Gaussian noise)."""
    n = run.x.shape[0] // 2
    transient = run.t < TRANSIENT_S
    result = {}
    for name, v in velocity_signals(run, dt, omega_c, zeta_c).items():
        e = v - run.x[n:]
        part = {}
        for label, mask in (("transient", transient), ("steady", ~transient)):
            part[f"rms_{label}"] = np.sqrt(np.mean(e[:, mask] ** 2, axis=1)).tolist()
            part[f"peak_{label}"] = np.max(np.abs(e[:, mask]), axis=1).tolist()
        with np.errstate(invalid="ignore", divide="ignore"):   # a noise-free signal
            part["spike_factor"] = (np.array(part["peak_steady"])
                                    / np.array(part["rms_steady"])).tolist()
        result[name] = part
    return result
