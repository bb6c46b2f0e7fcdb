"""What a robot's default scenario is made of: process noise scaled to its inertia, feedback gains
a decade below the sample rate's Nyquist frequency, and a reference whose torque its effort
limits can give.

Numerics on a loaded generated model (its M and N); :func:`runtime.core.scenario.default_scenario`
assembles the scenario.
"""

from __future__ import annotations

import math

import numpy as np

from itogen.runtime.core.loader import GeneratedModel

#: σ_a [rad·s^-1.5]: the default process noise, an acceleration noise σ_a dB on every joint
#: whatever its inertia and coupling (the ``sigma_a`` scenario key). Torque noise scaled per
#: joint over-drives a coupled arm's light joints: σ_a·M_ii gave 20× σ_a on the double
#: pendulum's elbow; σ_a/(M⁻¹)_ii let a prismatic joint's noise leak into a 2e-3 kg·m² wrist
#: (20 mrad of error); σ_a·M(q_c) drifts with the configuration (SO-100's 20 g jaw: 9.4 mrad
#: at 0.3 rad swings). σ_a is Test A's σ_w = 1e-3 N·m·s^½ over the geometric mean of the
#: Phantom's (diagonal) M at Test A's centre q = 0 (m11 = α1 + α2 + α5 = 5.27e-3, M22 = α6 =
#: 1.92e-3 kg·m²): the Phantom's default noise is Test A's on average, where Test A's σ_w
#: gives a 1e-4 kg·m² wrist 10 rad·s^-1.5.
SIGMA_A = 1e-3 / math.sqrt(5.27e-3 * 1.92e-3)
#: The share of a joint's effort limit that the reference's own torque may take; the rest is
#: for feedback and noise.
EFFORT_SHARE = 0.5
#: Reference samples per period at which its torque is checked.
PERIOD_SAMPLES = 64
#: Times the amplitude of a joint whose torque does not fit is halved, at most.
MAX_HALVINGS = 6


def inertia_at(gen: GeneratedModel, q) -> np.ndarray:
    """M(q) [kg·m², kg] at nominal θ, as a dense n × n array."""
    M = gen.fast("M")(q=np.asarray(q, float), theta=gen.theta_nominal)["M"]
    return np.asarray(M).reshape(gen.n, gen.n)


def apparent_inertia(gen: GeneratedModel, q) -> np.ndarray:
    """1/(M⁻¹)_ii [kg·m², kg]: the inertia a torque at joint i meets, the other joints free."""
    return 1 / np.diag(np.linalg.inv(inertia_at(gen, q)))


def feedback_frequency(omega0: float, dt: float) -> float:
    """ω0 [rad/s], at most a tenth of the Nyquist frequency π/Δ of the sample rate."""
    return min(float(omega0), math.pi / (10 * dt))


def reference_torque(gen: GeneratedModel, reference: dict, *, samples=PERIOD_SAMPLES):
    """max over one period of |M(q_d) q̈_d + N(q_d, q̇_d)| per joint [N·m]: the torque the
    reference asks for (inertia, Coriolis, gravity, damping) before any feedback."""
    a, ph, c = (np.asarray(reference[k], float) for k in ("amplitude", "phase", "offset"))
    w = 2 * math.pi * reference["frequency"]
    period = 1 / reference["frequency"] if reference["frequency"] > 0 else 1.0
    M, N, theta = gen.fast("M"), gen.fast("N"), gen.theta_nominal
    worst = np.zeros(gen.n)
    for t in np.linspace(0, period, samples, endpoint=False):
        arg = w * t + ph
        q, qdot, qddot = a * np.sin(arg) + c, a * w * np.cos(arg), -a * w**2 * np.sin(arg)
        tau = (np.asarray(M(q=q, theta=theta)["M"]).reshape(gen.n, gen.n) @ qddot
               + np.ravel(N(q=q, qdot=qdot, theta=theta)["N"]))
        worst = np.maximum(worst, np.abs(tau))
    return worst


def gravity_share(gen: GeneratedModel, q, tau_max) -> np.ndarray:
    """|N(q, 0)|_i / τ_max,i: the share of each joint's bound that holding still at q takes."""
    N = gen.fast("N")(q=np.asarray(q, float), qdot=np.zeros(gen.n), theta=gen.theta_nominal)
    return np.abs(np.ravel(N["N"])) / np.asarray(tau_max, float)


def fit_centre(gen: GeneratedModel, centre, amplitude, lo, hi, tau_max) -> np.ndarray:
    """A reference centre where holding still takes little of the effort bounds: each joint
    kept ``amplitude`` inside its range [rad or m], two sweeps joint by joint over five points
    of its range (the middle of the range can be a maximum of gravity, where a gradient is
    zero), then a local minimum of Σ_i (|N_i(q, 0)|/τ_max,i)⁴ (a smooth stand-in for the
    largest share). For an arm whose middle pose needs nearly all of a shoulder's bound against
    gravity (TALOS's arm: 21.7 of 22.3 N·m)."""
    from scipy.optimize import minimize

    a = np.asarray(amplitude, float)
    lower, upper = np.minimum(lo + a, centre), np.maximum(hi - a, centre)

    def cost(q):
        return float(np.sum(gravity_share(gen, q, tau_max) ** 4))

    q = np.array(centre, float)
    for _ in range(2):
        for i in range(gen.n):
            tries = [np.r_[q[:i], v, q[i + 1:]] for v in np.linspace(lower[i], upper[i], 5)]
            q = min([q, *tries], key=cost)
    found = minimize(cost, q, method="L-BFGS-B", bounds=list(zip(lower, upper)))
    return found.x if np.all(np.isfinite(found.x)) and found.fun <= cost(q) else q


def fit_amplitudes(gen: GeneratedModel, reference: dict, tau_max) -> tuple[list, list[str]]:
    """The reference's amplitudes, each joint's halved (up to :data:`MAX_HALVINGS` times)
    while its torque exceeds :data:`EFFORT_SHARE` of its bound; and a note per joint whose
    torque does not fit even at rest (gravity or damping beyond the bound at the centre)."""
    tau_max = np.asarray(tau_max, float)
    ref = dict(reference, amplitude=list(reference["amplitude"]))
    for _ in range(MAX_HALVINGS):
        over = reference_torque(gen, ref) > EFFORT_SHARE * tau_max
        if not over.any():
            return ref["amplitude"], []
        ref["amplitude"] = [a / 2 if o else a for a, o in zip(ref["amplitude"], over)]
    torque = reference_torque(gen, ref)
    names = gen.manifest.get("joint_names") or [str(j + 1) for j in range(gen.n)]
    notes = [f"joint {names[j]}: the reference needs {torque[j]:.3g} N·m, over "
             f"{EFFORT_SHARE:g} of its bound {tau_max[j]:.3g} N·m even at a small amplitude"
             for j in np.flatnonzero(torque > EFFORT_SHARE * tau_max)]
    return ref["amplitude"], notes
