"""What identification takes of a robot's tree: the full regressor W(q, q̇, q̈) = [Y | Y_f]
(:func:`~itogen.symbolic.dynamics.regressor.full_regressor_function`), its columns' names, and
the URDF's own values of its parameters, p⁰ = (π⁰, φ⁰), in the same order; and the generated
group that compiles W for a URDF's model."""

from __future__ import annotations

import numpy as np

from itogen.symbolic.dynamics.models.kinematic_tree import KinematicTree
from itogen.symbolic.dynamics.regressor import (
    friction_names,
    nominal_friction,
    standard_names,
    standard_parameters_function,
)


def parameter_names(tree: KinematicTree) -> list[str]:
    """p's names: π's (``<link>.<field>``), then φ's (``<joint>.<field>``)."""
    return standard_names(tree) + friction_names(tree)


def prior_parameters(tree: KinematicTree) -> np.ndarray:
    """p⁰: the URDF's standard parameters (its θ through the bodies' inertias) and its
    friction (damping as f_v, friction as f_c, no offset)."""
    pi = np.array(standard_parameters_function(tree)(tree.layout.nominal)).ravel()
    return np.concatenate([pi, nominal_friction(tree)])


def generated(ws, *, sx_only: bool = False) -> dict[str, list]:
    """The ``identification`` group of a URDF's model: ``full_regressor`` (compiled on first
    use); none for a model written as energies (it has no tree)."""
    build = ws.model.regressor
    return {} if build is None else {"identification": [build()]}

