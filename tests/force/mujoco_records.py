"""Records from another physics engine: MuJoCo loads the URDF (its own parser: damping, and the
URDF's ``friction`` as its dry ``frictionloss``), a PD-plus-bias controller built on MuJoCo's
own M and bias forces commands the joints at 1 kHz (held over 10 MuJoCo steps), and a force on
a body's centre of mass pushes during a window. The truth τ_ext = J_comᵀ f comes from MuJoCo's
Jacobian. No line of itogen computes any of it."""

from __future__ import annotations

import re

import numpy as np


def strip_geometry(urdf: str) -> str:
    """The URDF without visual and collision elements (their meshes are not in the fixtures;
    the dynamics do not need them)."""
    for tag in ("visual", "collision"):
        urdf = re.sub(rf"<{tag}\b.*?</{tag}>", "", urdf, flags=re.S)
    return urdf


def mujoco_record(urdf: str, joints: list[str], *, body: str, force, duration: float = 2.0,
                  contact=(0.8, 1.5), dt: float = 1e-3, substeps: int = 10,
                  sigma_q: float = 1e-5, seed: int = 0, omega: float = 20.0,
                  amplitude: float = 0.3, q0=None):
    """(t, z, τ, τ_ext), rows: samples, columns in ``joints``' order: MuJoCo's simulation of
    ``urdf`` (text) tracking q0 + amplitude·sin(2t + i) by τ = bias + M(ω²e − 2ω q̇), ``body``
    pushed by the world ``force`` [N] at its centre of mass during ``contact``; encoders with
    N(0, σ_q²) noise."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(strip_geometry(urdf))
    model.opt.timestep = dt / substeps
    data = mujoco.MjData(model)
    qpos = np.array([model.joint(name).qposadr[0] for name in joints])
    dof = np.array([model.joint(name).dofadr[0] for name in joints])
    n = len(joints)
    q0 = np.zeros(n) if q0 is None else np.asarray(q0, float)
    data.qpos[qpos] = q0
    mujoco.mj_forward(model, data)
    target_body, force = model.body(body).id, np.asarray(force, float)
    t = np.arange(int(round(duration / dt)) + 1) * dt
    M_full, jacp = np.zeros((model.nv, model.nv)), np.zeros((3, model.nv))
    z, tau, ext = (np.empty((t.size, n)) for _ in range(3))
    rng = np.random.default_rng(seed)
    for k, s in enumerate(t):
        mujoco.mj_forward(model, data)
        q, v = data.qpos[qpos].copy(), data.qvel[dof].copy()
        mujoco.mj_fullM(model, data, M_full)
        M = M_full[np.ix_(dof, dof)]
        target = q0 + amplitude * np.sin(2 * s + np.arange(n))
        rate = 2 * amplitude * np.cos(2 * s + np.arange(n))
        command = data.qfrc_bias[dof] + M @ (omega ** 2 * (target - q)
                                             + 2 * omega * (rate - v))
        pushing = contact[0] <= s < contact[1]
        mujoco.mj_jacBodyCom(model, data, jacp, None, target_body)
        ext[k] = (jacp[:, dof].T @ force) if pushing else 0.0
        z[k], tau[k] = q + sigma_q * rng.standard_normal(n), command
        data.qfrc_applied[:] = 0.0
        data.qfrc_applied[dof] = command
        data.xfrc_applied[:] = 0.0
        if pushing:
            data.xfrc_applied[target_body, :3] = force
        for _ in range(substeps):
            mujoco.mj_step(model, data)
    return t, z, tau, ext
