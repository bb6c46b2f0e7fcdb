"""Identification records from another physics engine: MuJoCo simulates the true URDF (its own
parser: damping, and the URDF's ``friction`` as its dry ``frictionloss``), tracking a reference by
a feedforward computed from the CAD guess (itogen's, as a user's controller would use its own
model) plus PD on the encoders, at 1 kHz held over 10 MuJoCo steps, with white torque noise that
the recorded command does not show. No line of itogen integrates the arm."""

from __future__ import annotations

import numpy as np

from tests.force.mujoco_records import strip_geometry


def mujoco_identification_record(urdf_text: str, joints, reference, feedforward, mass, *,
                                 sigma_q: float = 1e-4, sigma_w: float = 0.02, seed: int = 0,
                                 substeps: int = 10, omega: float = 20.0):
    """(t, z, τ) of MuJoCo's arm tracking ``reference`` = (t, q_d, q̇_d, q̈_d) by
    τ = ``feedforward`` + ``mass(z)``(ω² e + 2ω ė) (the guess's M), encoders with σ_q noise, the
    applied torque τ + σ_w/√Δ N(0, 1) held over each sample."""
    import mujoco

    t, q_d, qd_d, _ = reference
    dt = float(t[1] - t[0])
    model = mujoco.MjModel.from_xml_string(strip_geometry(urdf_text))
    model.opt.timestep = dt / substeps
    data = mujoco.MjData(model)
    qpos = np.array([model.joint(name).qposadr[0] for name in joints])
    dof = np.array([model.joint(name).dofadr[0] for name in joints])
    data.qpos[qpos], data.qvel[dof] = q_d[0], qd_d[0]
    mujoco.mj_forward(model, data)
    rng = np.random.default_rng(seed)
    n = len(joints)
    z, tau = np.empty((len(t), n)), np.empty((len(t), n))
    v_hat, a = np.zeros(n), 1 - np.exp(-2 * np.pi * 30.0 * dt)
    for k in range(len(t)):
        z[k] = data.qpos[qpos] + sigma_q * rng.standard_normal(n)
        if k:
            v_hat += a * ((z[k] - z[k - 1]) / dt - v_hat)
        tau[k] = feedforward[k] + np.asarray(mass(z[k])) @ (
            omega ** 2 * (q_d[k] - z[k]) + 2 * omega * (qd_d[k] - v_hat))
        data.qfrc_applied[:] = 0.0
        data.qfrc_applied[dof] = tau[k] + sigma_w / np.sqrt(dt) * rng.standard_normal(n)
        for _ in range(substeps):
            mujoco.mj_step(model, data)
    return t, z, tau
