"""``itogen check --urdf PATH``: the checks of a URDF robot's model.

Its conventions: docs/urdf.md. Pinocchio's model of the same robot is built
from the file and the manifest's record of what the model did to it: locked joints locked
(``buildReducedModel``), mimic joints made mimics (``transformJointIntoMimic``), repaired
inertias put into their bodies.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from itogen.runtime.core.checks import Check, claim, rel_error
from itogen.runtime.model.checks import check_casadi_vs_sympy, check_psi_jac_fd

#: The sympy twin is run for URDF models up to this many joints (its Lagrangian grows fast).
SYMPY_MAX_N = 3
N_STATES = 100


def _lock(pm, locked: Mapping[str, float]):
    """Pinocchio's model with the joints of ``locked`` held at their positions."""
    import pinocchio as pin

    if not locked:
        return pm
    q_ref = pin.neutral(pm)
    for name, value in locked.items():
        q_ref[pm.joints[pm.getJointId(name)].idx_q] = value
    return pin.buildReducedModel(pm, [pm.getJointId(name) for name in locked], q_ref)


def _repair(pm, path: str, repairs: Mapping[str, dict]) -> None:
    """Each repaired link's rotational inertia changed in its Pinocchio body (mass and centre
    of mass unchanged, so the change is the same about any point: about the body's centre of
    mass too)."""
    import pinocchio as pin

    from itogen.symbolic.dynamics.models.urdf import read_urdf

    links = {link.name: link for link in read_urdf(path).links}
    for name, record in repairs.items():
        frame = pm.frames[pm.getFrameId(name)]
        inertial = links[name].inertial
        xx, xy, xz, yy, yz, zz = np.subtract(record["repaired"], record["inertia"])
        delta = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        R = frame.placement.rotation @ inertial.rotation      # inertial axes in the body's
        body = pm.inertias[frame.parentJoint]
        pm.inertias[frame.parentJoint] = pin.Inertia(body.mass, body.lever,
                                                     body.inertia + R @ delta @ R.T)


def _mimic(pm, extra: Mapping):
    """``(model, D)``: the mimic joints made mimics, and the viscous matrix Sᵀ diag(d) S of
    the tree's damping d on q (Pinocchio drops a mimic joint's damping; the model keeps it)."""
    import pinocchio as pin

    names = [pm.names[i] for i in range(1, pm.njoints)]
    mimics = extra.get("mimic_joints", {})
    columns = {name: k for k, name in enumerate(extra["joint_names"])}
    S = np.zeros((len(names), len(columns)))
    for row, name in enumerate(names):
        leader = mimics[name]["joint"] if name in mimics else name
        S[row, columns[leader]] = mimics[name]["multiplier"] if name in mimics else 1.0
    D = S.T @ np.diag(pm.damping) @ S
    for name, m in mimics.items():
        pm = pin.transformJointIntoMimic(pm, pm.getJointId(m["joint"]), pm.getJointId(name),
                                         m["multiplier"], m["offset"])
    return pm, D


def pinocchio_model(path, *, mimic: bool = False):
    """Pinocchio's model of a URDF file, read with each rpy angle that itogen's reader takes
    as a multiple of π/6 written as it (:func:`~symbolic.dynamics.models.urdf.
    snapped_urdf_text`): the oracle of the rotations itogen builds, not of the file's rounding
    of π/2 (docs/urdf.md, "Rotations snapped")."""
    import pinocchio as pin

    from itogen.symbolic.dynamics.models.urdf import snapped_urdf_text

    return pin.buildModelFromXML(snapped_urdf_text(Path(path).read_text()), mimic=mimic)


def pinocchio_reference(path: str, extra: Mapping):
    """``(model, D)``: Pinocchio's model of the robot a manifest's ``extra`` describes, and
    its viscous matrix D [N·m·s/rad]."""
    pm = _lock(pinocchio_model(path), extra.get("locked_joints", {}))
    _repair(pm, path, extra.get("inertia_repairs", {}))
    return _mimic(pm, extra)


def _reference(pm, D, q, v, tau):
    """Pinocchio's M, N + D q̇ and q̈ (aba; M⁻¹(τ − N) with mimic joints, which aba lacks).
    A fresh Data per call: Pinocchio 4.1's crba, called again on one Data at another q, is
    wrong when a mimic joint has children."""
    import pinocchio as pin

    data = pm.createData()
    M = pin.crba(pm, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    N = pin.nonLinearEffects(pm, data, q, v) + D @ v
    mimic = any(pm.joints[i].shortname() == "JointModelMimic" for i in range(1, pm.njoints))
    a = np.linalg.solve(M, tau - N) if mimic else pin.aba(pm, data, q, v, tau - D @ v)
    return M, N, a


def check_pinocchio(path: str, build: Callable) -> Callable[[], Check]:
    """M, N (+ damping q̇) and forward dynamics against Pinocchio's crba, nonLinearEffects
    and aba at random states inside the limits, 1e-10 relative."""
    def run() -> Check:
        from itogen.runtime.model.checks import _workspace

        model = build()
        pm, D = pinocchio_reference(path, model.manifest_extra)
        rng = np.random.default_rng(0)
        lo, hi = np.maximum(model.q_lower, -np.pi), np.minimum(model.q_upper, np.pi)
        ws = _workspace(model)
        M_f, N_f = ws.function("M"), ws.function("N")
        psi, theta, worst = ws.function("psi"), model.param_nominal, 0.0
        for _ in range(N_STATES):
            q, v = rng.uniform(lo, hi), rng.uniform(-2, 2, model.n)
            tau = rng.uniform(-5, 5, model.n)
            M_ref, N_ref, a_ref = _reference(pm, D, q, v, tau)
            a = np.array(psi(np.r_[q, v], tau, theta)).ravel()[model.n:]
            worst = max(worst, rel_error(np.array(M_f(q, theta)), M_ref),
                        rel_error(np.array(N_f(q, v, theta)).ravel(), N_ref),
                        rel_error(a, a_ref))
        return claim(f"urdf_equals_pinocchio[{model.name}]", "max relative error", worst, "≤",
                     1e-10, f"CRBA, RNEA + damping, forward dynamics vs Pinocchio at {N_STATES} "
                     "random states")

    run.__name__ = "urdf_equals_pinocchio"
    return run


def urdf_checks(path: str, *, lock: Mapping[str, float | None] | None = None,
                fix_inertia: bool = False) -> list[Callable[[], Check]]:
    """Pinocchio (when installed), the sympy twin (n ≤ 3) and psi_jac by differences, of the
    model :func:`~symbolic.dynamics.models.from_urdf` makes with ``lock`` and ``fix_inertia``."""
    from pathlib import Path

    from itogen.runtime.core.urdf import check_urdf_path
    from itogen.symbolic.dynamics.models import from_urdf

    check_urdf_path(Path(path))
    build = functools.cache(lambda: from_urdf(path, lock=lock, fix_inertia=fix_inertia))
    name = build().name                 # each check names the robot, as Pinocchio's does
    checks = [check_psi_jac_fd(name, build=build)]
    try:
        import pinocchio  # noqa: F401
        checks.insert(0, check_pinocchio(str(path), build))
    except ImportError:
        pass
    if build().n <= SYMPY_MAX_N:
        checks.append(check_casadi_vs_sympy(name, build=build))
    return checks
