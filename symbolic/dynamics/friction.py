"""A joint's dry (Coulomb) friction, smoothed so that a filter can differentiate it: the URDF's
``<dynamics friction>`` as f_c tanh(q̇/v_ε)."""

from __future__ import annotations

import casadi as ca


def coulomb_torque(qdot, coulomb, v_eps):
    """The joints' dry friction, smoothed: f_c ⊙ tanh(q̇/v_ε) [N·m] (a URDF's
    ``<dynamics friction>``), and its slope ∂/∂q̇ = f_c ⊙ sech²(q̇/v_ε)/v_ε ≥ 0."""
    t = ca.tanh(qdot / v_eps)
    return coulomb * t, coulomb * (1 - t ** 2) / v_eps
