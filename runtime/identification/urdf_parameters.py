"""Standard parameters p = (π, φ) back in the URDF's own terms: θ for the generated code (the
filter of ``--method ml``) and the links' ``<inertial>`` and joints' ``<dynamics>`` for the
identified URDF."""

from __future__ import annotations

import numpy as np


def real_bodies(model, p) -> list[bool]:
    """Per body: whether p's π of it is a real body (pseudo-inertia positive definite; a
    massless body of a massless URDF body counts as real)."""
    from itogen.symbolic.identification.consistency import log_cholesky_of

    out = []
    for b in range(model.inertial // 10):
        pi = np.asarray(p, float)[10 * b:10 * b + 10]
        if not np.any(pi) and not model.prior[10 * b]:
            out.append(True)
            continue
        try:
            log_cholesky_of(pi)
            out.append(True)
        except ValueError:
            out.append(False)
    return out


def inertials_of(model, p):
    """Per link its ``(mass, com, inertia about the com)`` of p (None: no ``<inertial>``), and
    the notes: on folded links (:func:`~symbolic.identification.urdf_out.body_inertials`),
    and on bodies whose π is not a real body, which a URDF cannot hold: those keep the
    file's values."""
    from itogen.symbolic.identification.urdf_out import body_inertials

    pi = np.asarray(p, float)[:model.inertial].copy()
    notes = []
    for b, real in enumerate(real_bodies(model, p)):
        if not real:
            pi[10 * b:10 * b + 10] = model.prior[10 * b:10 * b + 10]
            link = model.tree.bodies[b][0].link.name
            notes.append(f"{link}: the estimate is not a real body (its pseudo-inertia is not "
                         "positive definite); the URDF keeps the input's <inertial>, "
                         "identify.json the estimate")
    inertials, folded = body_inertials(model.tree, pi)
    return inertials, folded + notes


def friction_of(model, p) -> dict[str, tuple[float, float, float]]:
    """Per joint of q its (f_v, f_c, f_o)."""
    phi = np.asarray(p, float)[model.inertial:].reshape(-1, 3)
    return {j: tuple(float(v) for v in row) for j, row in zip(model.joints, phi, strict=True)}


def theta_of(model, p):
    """(θ, f_c, f_o) of p for the URDF's generated code: each link's slots from
    :func:`inertials_of` (a link it drops gets zeros), each joint's damping its f_v (a mimic
    joint's 0: f_v already holds what it adds)."""
    layout = model.tree.layout
    theta = layout.nominal.copy()
    inertials, _ = inertials_of(model, p)
    for name, value in inertials.items():
        slots = layout.inertials.get(name)
        if slots is None:
            if value is None:
                continue
            raise ValueError(f"link {name!r} has no mass in the URDF: its identified inertial "
                             "cannot be given to the URDF's generated code")
        idx = [slots.mass, *slots.com, *slots.inertia]
        if value is None:
            theta[idx] = 0.0
            continue
        mass, com, I = value
        theta[idx] = [mass, *com, I[0, 0], I[0, 1], I[0, 2], I[1, 1], I[1, 2], I[2, 2]]
    friction = friction_of(model, p)
    for joint, k in zip(model.tree.movable, layout.damping, strict=True):
        theta[k] = friction[joint.name][0] if joint.name in friction else 0.0
    f = np.array(list(friction.values()))
    return theta, f[:, 1], f[:, 2]
