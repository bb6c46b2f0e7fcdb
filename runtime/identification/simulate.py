"""Records to identify from, made by itogen's own plant (the report's section and the tests; the
tests also use MuJoCo's): an arm whose true URDF has friction tracks a multisine by a
feedforward from a CAD-guess URDF plus PD on the encoders, with white torque noise on the plant
that the commanded τ does not show, and noisy encoders.

Also the CAD guess itself: a URDF's masses, centres of mass and inertias perturbed (each link
a real body still) and its friction dropped.
"""

from __future__ import annotations

import numpy as np

from itogen.runtime.force.record import ForceRecord

#: The PD's bandwidth [rad/s] (through the guess's M(q): τ_PD = M(z)(ω² e + 2ω ė), which
#: decouples the joints as a computed-torque law does) and the encoders' low-passed
#: difference for its velocity [Hz].
OMEGA = 20.0
VELOCITY_CUTOFF = 30.0
SUBSTEPS = 8


def multisine(limits, seconds: float, *, dt: float = 1e-3, seed: int = 0, share: float = 0.3,
              frequencies=(0.2, 0.5, 0.9)):
    """(t, q_d, q̇_d, q̈_d): per joint a sum of sines about the middle of its range, of total
    amplitude ``share`` of the half-range (at most 1 rad), random phases, starting from rest
    by a smooth 1 s ramp-in of the amplitude."""
    rng = np.random.default_rng(seed)
    lo, hi = (np.clip(np.asarray(v, float), -np.pi, np.pi) for v in (limits.lower,
                                                                     limits.upper))
    mid, half = (lo + hi) / 2, np.minimum((hi - lo) / 2, 1.0 / share)
    t = np.arange(int(round(seconds / dt)) + 1) * dt
    n, w = mid.size, 2 * np.pi * np.asarray(frequencies)
    phase = rng.uniform(0, 2 * np.pi, (n, len(w)))
    amp = share * half[:, None] / len(w) * rng.uniform(0.7, 1.0, (n, len(w)))
    ramp = np.clip(t, 0, 1.0)
    s = np.sin(w[None, None, :] * t[:, None, None] + phase[None])        # K × n × F
    c = np.cos(w[None, None, :] * t[:, None, None] + phase[None])
    base = (amp[None] * s).sum(-1)
    rate = (amp[None] * w * c).sum(-1)
    acc = -(amp[None] * w ** 2 * s).sum(-1)
    r = ramp[:, None] ** 3 * (10 - 15 * ramp[:, None] + 6 * ramp[:, None] ** 2)
    dr = 30 * ramp[:, None] ** 2 * (1 - ramp[:, None]) ** 2 * (t[:, None] < 1)
    ddr = 60 * ramp[:, None] * (1 - ramp[:, None]) * (1 - 2 * ramp[:, None]) * (t[:, None] < 1)
    q = mid + r * base
    qd = r * rate + dr * base
    qdd = r * acc + 2 * dr * rate + ddr * base
    return t, q, qd, qdd


def simulate_record(plant, theta, coulomb, feedforward, mass, reference, *, sigma_q: float,
                    sigma_w: float, seed: int = 0, v_eps: float = 1e-2) -> ForceRecord:
    """The record (t, z, τ) of the true arm (``plant``: its generated ``psi`` as a fast
    callable, ``theta`` its θ, ``coulomb`` its f_c per joint) tracking ``reference`` (t, q_d,
    q̇_d, q̈_d) by τ = ``feedforward`` (K × n, the CAD model's inverse dynamics of the
    reference) + PD on the encoders through ``mass(q)``, the CAD model's M.
    RK4 over :data:`SUBSTEPS` substeps a sample; the torque noise (intensity σ_w, per joint)
    is held over each sample."""
    t, q_d, qd_d, _ = reference
    dt, (K, n) = float(t[1] - t[0]), q_d.shape
    rng = np.random.default_rng(seed)
    x = np.r_[q_d[0], qd_d[0]]
    z, tau = np.empty((K, n)), np.empty((K, n))
    v_hat, a = np.zeros(n), 1 - np.exp(-2 * np.pi * VELOCITY_CUTOFF * dt)
    h, coulomb = dt / SUBSTEPS, np.asarray(coulomb, float)

    def f(state, torque):
        friction = coulomb * np.tanh(state[n:] / v_eps)
        return np.asarray(plant(state, torque - friction, theta)).ravel()

    for k in range(K):
        z[k] = x[:n] + sigma_q * rng.standard_normal(n)
        if k:
            v_hat += a * ((z[k] - z[k - 1]) / dt - v_hat)
        tau[k] = feedforward[k] + np.asarray(mass(z[k])) @ (
            OMEGA ** 2 * (q_d[k] - z[k]) + 2 * OMEGA * (qd_d[k] - v_hat))
        applied = tau[k] + sigma_w / np.sqrt(dt) * rng.standard_normal(n)
        for _ in range(SUBSTEPS):
            k1 = f(x, applied)
            k2 = f(x + h / 2 * k1, applied)
            k3 = f(x + h / 2 * k2, applied)
            k4 = f(x + h * k3, applied)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if not np.all(np.isfinite(x)):
            raise RuntimeError(f"the simulated arm diverged at t = {t[k]:g} s")
    return ForceRecord(t=t, q=z, tau=tau, dt=dt)


def perturbed_inertials(model, *, seed: int, mass: float = 0.2, com: float = 0.015,
                        inertia: float = 0.3) -> dict:
    """Per massive body's link its (m, c, I_c) with m × (1 ± ``mass``), c ± ``com`` [m] per
    axis, I_c × (1 ± ``inertia``) (uniform draws; still a real body: I_c's scale is one factor,
    and the triangle inequality holds for a scaled inertia)."""
    from itogen.runtime.identification.urdf_parameters import inertials_of

    rng = np.random.default_rng(seed)
    out = {}
    inertials, _ = inertials_of(model, model.prior)
    for name, value in inertials.items():
        if value is None:
            continue
        m, c, I = value
        out[name] = (m * (1 + rng.uniform(-mass, mass)), c + rng.uniform(-com, com, 3),
                     I * (1 + rng.uniform(-inertia, inertia)))
    return out


def identification_case(urdf, folder, *, seconds: float = 10.0, seed: int = 0,
                        damping: float = 0.05, coulomb: float = 0.0, sigma_q: float = 1e-4,
                        sigma_w: float = 0.02) -> dict:
    """A user's situation, made up in ``folder``: truth.urdf (the packaged ``urdf`` with
    ``damping`` and dry friction ``coulomb`` on every joint), cad.urdf (its guess:
    :func:`perturbed_inertials`, no friction), and two records of the true arm driven by the
    guess, rec.csv and val.csv (other multisines, other noise). The plant is the packaged
    URDF's generated code with the truth's θ (the same tree). Returns the models and paths."""
    from pathlib import Path

    from itogen.runtime.core.loader import load
    from itogen.runtime.core.urdf import generated_for_urdf
    from itogen.runtime.force.record import write_force_record
    from itogen.runtime.identification.model import identification_model
    from itogen.runtime.identification.urdf_parameters import theta_of
    from itogen.symbolic.identification.urdf_out import identified_urdf

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    joints = identification_model(urdf).joints
    (folder / "truth.urdf").write_text(identified_urdf(
        urdf, {}, {j: (damping, coulomb) for j in joints}, "the truth"), encoding="utf-8")
    truth = identification_model(folder / "truth.urdf")
    (folder / "cad.urdf").write_text(identified_urdf(
        urdf, perturbed_inertials(truth, seed=seed + 1), {j: (0.0, 0.0) for j in joints},
        "a CAD guess"), encoding="utf-8")
    cad = identification_model(folder / "cad.urdf")
    gen = load(str(generated_for_urdf(urdf, quiet=True)))
    theta, f_c, _ = theta_of(truth, truth.prior)
    cad_theta = theta_of(cad, cad.prior)[0]
    paths = {}
    for name, k in (("rec", 0), ("val", 1)):
        reference = multisine(truth.limits, seconds, seed=seed + 10 * k)
        mass = gen.fast("M")
        record = simulate_record(gen.fast("psi"), theta, f_c, cad.torque(*reference[1:]),
                                 lambda q, mass=mass: mass(q, cad_theta),
                                 reference, sigma_q=sigma_q, sigma_w=sigma_w,
                                 seed=seed + 100 + k)
        paths[name] = write_force_record(folder / f"{name}.csv", record, joints)
        paths[name + "_record"] = record
    return {"truth": truth, "cad": cad, "gen": gen, "folder": folder, **paths}
