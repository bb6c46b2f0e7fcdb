"""A URDF's identification model: its full regressor, parameter names, the URDF's values and the
base parameters, found numerically once per model."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from itogen.runtime.core.errors import ItogenError

if TYPE_CHECKING:
    from itogen.symbolic.identification.base_parameters import BaseParameters
    from itogen.symbolic.identification.excitation import Limits

#: Random states the base parameters are found at, and their spread: q within the joints'
#: limits (±π where there are none), q̇ in ±2, q̈ in ±5 per joint.
BASE_STATES = 400
BASE_SEED = 0


@dataclass(frozen=True, eq=False)
class IdentificationModel:
    """``regressor(q, q̇, q̈) → W`` (n × P, a CasADi Function), ``names`` and ``prior`` p⁰ of
    its P columns (the first ``inertial`` = 10·bodies are π, then φ), its ``base`` parameters,
    the joints of q and their ``limits``."""

    urdf: Path
    tree: object
    regressor: ca.Function
    names: tuple[str, ...]
    prior: np.ndarray
    inertial: int
    base: BaseParameters
    limits: Limits

    @property
    def joints(self) -> list[str]:
        return [j.name for j in self.tree.q_joints]

    @property
    def n(self) -> int:
        return self.tree.n

    def stacked(self, q, qd, qdd) -> np.ndarray:
        """W at every row of the K × n states, (K·n) × P, sample by sample."""
        from itogen.symbolic.identification.base_parameters import stacked

        return stacked(self.regressor, q, qd, qdd)

    def torque(self, q, qd, qdd, p=None) -> np.ndarray:
        """τ = W p (K × n) at each state; p: the URDF's values unless given."""
        p = self.prior if p is None else np.asarray(p, float)
        return (self.stacked(q, qd, qdd) @ p).reshape(-1, self.n)


def _limits(tree) -> Limits:
    from itogen.symbolic.identification.excitation import Limits

    joints = tree.q_joints
    lower = [-np.pi if j.lower is None else j.lower for j in joints]
    upper = [np.pi if j.upper is None else j.upper for j in joints]
    return Limits(lower=lower, upper=upper,
                  velocity=[j.velocity if j.velocity and j.velocity > 0 else None for j in joints],
                  effort=[j.effort if j.effort and j.effort > 0 else None for j in joints])


def random_states(limits: Limits, count: int, seed: int):
    """``count`` states (q, q̇, q̈), each count × n, spread as :data:`BASE_STATES` says."""
    rng = np.random.default_rng(seed)
    lo = np.maximum(np.asarray(limits.lower, float), -np.pi)
    hi = np.minimum(np.asarray(limits.upper, float), np.pi)
    n = lo.size
    return (rng.uniform(lo, hi, (count, n)), rng.uniform(-2, 2, (count, n)),
            rng.uniform(-5, 5, (count, n)))


def identification_model(urdf, *, lock=None, fix_inertia: bool = False) -> IdentificationModel:
    """The identification model of a URDF file (the same tree as every other command's)."""
    from itogen.symbolic.dynamics.models.kinematic_tree import build_tree
    from itogen.symbolic.dynamics.models.urdf import read_urdf
    from itogen.symbolic.dynamics.regressor import full_regressor_function
    from itogen.symbolic.identification.model import parameter_names, prior_parameters

    tree = build_tree(read_urdf(urdf), lock=lock, fix_inertia=fix_inertia)
    regressor = full_regressor_function(tree)
    names = tuple(parameter_names(tree))
    limits = _limits(tree)
    from itogen.symbolic.identification.base_parameters import base_parameters, stacked

    W = stacked(regressor, *random_states(limits, max(BASE_STATES, len(names)), BASE_SEED))
    base = base_parameters(W, names)
    if base.count == 0:
        raise ItogenError(f"{urdf}: no torque depends on any parameter: nothing to identify")
    return IdentificationModel(urdf=Path(urdf), tree=tree, regressor=regressor, names=names,
                               prior=prior_parameters(tree), inertial=10 * len(tree.bodies),
                               base=base, limits=limits)
