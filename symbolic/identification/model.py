"""What identification derives of a robot's tree, once: the full regressor
W(q, q̇, q̈) = [Y | Y_f] (inertial columns first, then three friction columns per joint) and the
URDF's own values of its parameters, p⁰ = (π⁰, φ⁰), in the same order."""

from __future__ import annotations

import casadi as ca
import numpy as np

from itogen.symbolic.dynamics.models.kinematic_tree import GRAVITY, KinematicTree
from itogen.symbolic.dynamics.regressor import (
    V_EPS,
    friction_names,
    friction_regressor_function,
    nominal_friction,
    regressor_function,
    standard_names,
    standard_parameters_function,
)


def full_regressor_function(tree: KinematicTree, gravity=GRAVITY,
                            v_eps: float = V_EPS) -> ca.Function:
    """``full_regressor(q, q̇, q̈) → W``, n × (10·bodies + 3n): τ = W p with p = (π, φ), the
    rigid bodies' regressor beside the joints' friction regressor."""
    n = tree.n
    q, qdot, qddot = (ca.SX.sym(name, n) for name in ("q", "qdot", "qddot"))
    Y = regressor_function(tree, gravity)(q, qdot, qddot)
    Y_f = friction_regressor_function(n, v_eps)(qdot)
    return ca.Function("full_regressor", [q, qdot, qddot], [ca.horzcat(Y, Y_f)],
                       ["q", "qdot", "qddot"], ["W"])


def parameter_names(tree: KinematicTree) -> list[str]:
    """p's names: π's (``<link>.<field>``), then φ's (``<joint>.<field>``)."""
    return standard_names(tree) + friction_names(tree)


def prior_parameters(tree: KinematicTree) -> np.ndarray:
    """p⁰: the URDF's standard parameters (its θ through the bodies' inertias) and its
    friction (damping as f_v, friction as f_c, no offset)."""
    pi = np.array(standard_parameters_function(tree)(tree.layout.nominal)).ravel()
    return np.concatenate([pi, nominal_friction(tree)])
