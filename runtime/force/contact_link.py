"""``itogen force --contact-link LINK [--contact-point x,y,z]``: the unknown is the world-frame
force f [N] at a point of one link, τ_ext = J_c(q)ᵀ f, beside the model's error torque τ_m at
each joint. The force EKF is the joint one's with this load (:mod:`symbolic.force.
contact_link`), compiled per link; its estimates of f are turned into external torques for
force.csv's τ columns, Cov τ = J_cᵀ Σ_f J_c, and its χ² test is on f.

Numerics only, beside loading the compiled step.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from itogen.runtime.core.errors import ItogenError


@dataclass(frozen=True)
class ContactLink:
    """The link, the point on it (its frame [m]) and the library of its compiled step,
    likelihood and J_c (:func:`runtime.core.urdf.contact_link_library`)."""

    link: str
    point: tuple[float, float, float]
    library: str

    def steps(self, count: int = 1):
        """The compiled ``force_link_step`` and ``count`` ``force_link_nll`` (one per thread),
        through the fast call."""
        return self._fast("force_link_step"), [self._fast("force_link_nll")
                                                for _ in range(count)]

    def jacobians(self, q) -> np.ndarray:
        """J_c at each configuration (N × 3 × n): the point's velocity per q̇, world axes."""
        q = np.asarray(q, float)
        point = np.asarray(self.point, float)
        if len(q) == 1:
            return self._jacobian(q[0], point)[0][None]
        return self._jacobian.batch(q, point)[0]

    def as_dict(self) -> dict:
        return {"link": self.link, "point": list(self.point)}

    def _fast(self, name: str):
        import casadi as ca

        from itogen.runtime.core.fastcall import FastFunction

        return FastFunction(self.library, ca.external(name, self.library), name=name)

    @functools.cached_property
    def _jacobian(self):
        return self._fast("force_link_jacobian")


def parse_point(text: str | None) -> tuple[float, float, float]:
    """``x,y,z`` [m] in the link's frame (None: its origin)."""
    if text is None:
        return (0.0, 0.0, 0.0)
    try:
        values = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(np.isfinite(values)):
        raise ItogenError.naming(f"{{contact_point}} is x,y,z in metres in the link's frame, "
                                 f"such as 0,0,0.1; not {text!r}")
    return values


def joint_torques(u, cov, jacobians):
    """The external torque τ = J_cᵀ f and Cov τ = J_cᵀ Σ_f J_c at each sample, from the
    estimates of u = [f; τ_m] (N × (3 + n)) and their covariances: the model's error torques
    τ_m are not external."""
    Jt = jacobians.transpose(0, 2, 1)                                      # N × n × 3
    return np.einsum("kij,kj->ki", Jt, u[:, :3]), Jt @ cov[:, :3, :3] @ jacobians


def link_forces(kinematics, q, estimates: dict) -> dict:
    """The force at a link's origin [N] (world axes) that explains each τ̂_ext, f = (J_vᵀ)⁺ τ̂,
    with its σ from the estimator's covariance, Cov f = A Σ Aᵀ, A = (J_vᵀ)⁺ — the least-norm
    force where J_v has rank below 3 (an arm of fewer joints, or at a singularity).

    ``kinematics``: the link's ``link_kinematics(q) -> (R, p, J)``; ``q`` (N × n) the
    configurations; ``estimates``: name → (τ̂ (N × n), covariance (N × n × n) or None)."""
    samples, n = q.shape
    J = np.asarray(kinematics.map(samples)(q.T)[2])               # 6 × (n·N), blocks per sample
    Jv = J[:3].reshape(3, samples, n).transpose(1, 0, 2)          # N × 3 × n
    A = np.linalg.pinv(np.transpose(Jv, (0, 2, 1)))               # N × 3 × n
    out = {}
    for name, (tau, cov) in estimates.items():
        force = np.einsum("kij,kj->ki", A, tau)
        sigma = (None if cov is None else
                 np.sqrt(np.einsum("kij,kjl,kil->ki", A, cov, A).clip(min=0)))
        out[name] = (force, sigma)
    return out
