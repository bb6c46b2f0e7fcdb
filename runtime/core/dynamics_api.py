"""A generated model's dynamics under the names a user looks for: the mass matrix, the bias
forces, gravity, forward and inverse dynamics — each one call of a generated function (M, N,
psi), θ the model's nominal one unless given.

They take and return numpy arrays for one state; :meth:`GeneratedModel.fast` gives the same
functions by their generated names for many calls (``fast("psi").batch(...)`` for N states).
"""

from __future__ import annotations

import numpy as np

#: The public names and the generated function behind each, for messages and docs/api.md.
PUBLIC = {"mass_matrix": "M", "bias_forces": "N", "gravity": "N", "forward_dynamics": "psi",
          "inverse_dynamics": "M, N"}


class Dynamics:
    """The dynamics of a loaded model (mixed into :class:`GeneratedModel`)."""

    n: int
    theta_nominal: np.ndarray

    def _theta(self, theta) -> np.ndarray:
        return self.theta_nominal if theta is None else np.asarray(theta, dtype=float)

    def mass_matrix(self, q, theta=None) -> np.ndarray:
        """M(q) [kg·m², or kg for a prismatic joint], n × n (the generated ``M``)."""
        return np.asarray(self.fast("M")(np.asarray(q, float), self._theta(theta))[0])

    def bias_forces(self, q, qdot, theta=None) -> np.ndarray:
        """N(q, q̇) [N·m]: Coriolis, centrifugal, gravity and viscous friction, so that
        τ = M(q) q̈ + N(q, q̇) (the generated ``N``)."""
        return np.asarray(self.fast("N")(np.asarray(q, float), np.asarray(qdot, float),
                                         self._theta(theta))[0]).reshape(-1)

    def gravity(self, q, theta=None) -> np.ndarray:
        """The gravity torques g(q) = N(q, 0) [N·m]."""
        return self.bias_forces(q, np.zeros(self.n), theta)

    def forward_dynamics(self, q, qdot, tau, theta=None) -> np.ndarray:
        """q̈ = M(q)⁻¹(τ − N(q, q̇)) [rad/s²]: the lower half of the drift ``psi`` (eq. 3.1)."""
        x = np.concatenate([np.asarray(q, float), np.asarray(qdot, float)])
        psi = np.asarray(self.fast("psi")(x, np.asarray(tau, float), self._theta(theta))[0])
        return psi.reshape(-1)[self.n:]

    def inverse_dynamics(self, q, qdot, qddot, theta=None) -> np.ndarray:
        """τ = M(q) q̈ + N(q, q̇) [N·m]."""
        return (self.mass_matrix(q, theta) @ np.asarray(qddot, float)
                + self.bias_forces(q, qdot, theta))
