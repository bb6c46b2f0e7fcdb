"""Base parameters (symbolic/identification/base_parameters.py): the count and the combinations
against a hand derivation on the planar double pendulum, the torques they reproduce on other
states, and the null space kept at the prior's values."""

from __future__ import annotations

import numpy as np
import pytest

from itogen.symbolic.dynamics.models.kinematic_tree import build_tree
from itogen.symbolic.dynamics.models.urdf import read_urdf
from itogen.symbolic.dynamics.regressor import (
    friction_names,
    friction_regressor_function,
    regressor_function,
    standard_names,
    standard_parameters_function,
)
from itogen.symbolic.identification.base_parameters import base_parameters, stacked
from tests.helpers import robot_urdf, tree_states

STATES = 60


def _base(name, seed=0, friction=True):
    tree = build_tree(read_urdf(robot_urdf(name)))
    q, v, a = tree_states(tree, STATES, seed)
    W, names = stacked(regressor_function(tree), q, v, a), standard_names(tree)
    if friction:
        W = np.hstack([W, stacked(friction_regressor_function(tree.n), v)])
        names = names + friction_names(tree)
    return tree, base_parameters(W, names)


def test_double_pendulum_base_parameters_are_the_hand_derivation():
    """Both joints turn about x, gravity along −z, joint 2 at p = (0.023, 0, 0.1) in link 1's
    frame. By hand (Khalil's regrouping): link 2 is seen through I_xx2, m c_y2, m c_z2, and its
    mass only through link 1's I_xx1 + m₂(p_y² + p_z²) and m c_z1 + m₂ p_z (m c_y1 + m₂ p_y
    with p_y = 0); link 1 through those and m c_y1. Six inertial base parameters, and three
    friction ones per joint: twelve."""
    tree, base = _base("double_pendulum")
    assert base.count == 12
    names = set(base.names)
    assert {"link1.I_xx + 0.01·link2.m", "link1.mc_z + 0.1·link2.m", "link1.mc_y",
            "link2.I_xx", "link2.mc_y", "link2.mc_z"} <= names
    assert {f"joint{j}.{f}" for j in (1, 2) for f in ("f_v", "f_c", "f_o")} <= names


@pytest.mark.parametrize("name", ["ur5_robot", "panda_arm", "baxter_arms"])
def test_base_parameters_reproduce_the_torques_on_states_not_stacked(name):
    """τ = W π equals W_ind π_b on another seed's states (to 1e-10 of the torques), and the
    base count does not change with the seed."""
    tree, base = _base(name, friction=False)
    _, other = _base(name, seed=7, friction=False)
    assert base.count == other.count < len(base.standard_names)
    pi = np.array(standard_parameters_function(tree)(tree.layout.nominal)).ravel()
    q, v, a = tree_states(tree, 20, seed=99)
    W = stacked(regressor_function(tree), q, v, a)
    tau = W @ pi
    np.testing.assert_allclose(W[:, list(base.independent)] @ base.base_of(pi), tau, rtol=0,
                               atol=1e-10 * np.max(np.abs(tau)))


def test_the_null_space_keeps_the_priors_values():
    """standard_of(base, prior) has the base parameters asked for, and the prior's values on the
    dependent and unidentifiable parameters."""
    tree, base = _base("ur5_robot", friction=False)
    prior = np.array(standard_parameters_function(tree)(tree.layout.nominal)).ravel()
    wanted = base.base_of(prior) * 1.2
    pi = base.standard_of(wanted, prior)
    np.testing.assert_allclose(base.base_of(pi), wanted, rtol=1e-12)
    kept = list(base.dependent) + list(base.unidentifiable)
    np.testing.assert_array_equal(pi[kept], prior[kept])
    assert base.unidentifiable, "the first link's mass, on its vertical axis, moves no torque"


def test_too_few_states_or_a_non_finite_regressor_is_refused():
    with pytest.raises(ValueError, match="at least as many rows"):
        base_parameters(np.ones((3, 5)), list("abcde"))
    W = np.ones((6, 2))
    W[0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        base_parameters(W, ["a", "b"])
