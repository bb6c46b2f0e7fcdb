"""Base parameters: the combinations of the standard parameters that the joint torques see.

τ = W π holds at every state, with W the regressor stacked at many states. Its columns are
dependent (a link's mass acts on the joints above it only through combinations with their
parameters; a parameter about a joint's axis of no motion not at all), so only W's column
space can be identified. Following Gautier (1990) numerically, as FIGAROH does with a QR:

- a column of norm ≤ ``tol`` × the largest is *unidentifiable*;
- the others are taken in π's order, each kept as *independent* if its residual after
  projection on the columns kept before it is > ``tol`` × its norm (columns scaled to norm 1,
  so that the test does not depend on units), else *dependent*;
- β solves W_ind β = W_dep (least squares, with its residual checked), so that
  W π = W_ind (π_ind + β π_dep): the base parameters are π_b = π_ind + β π_dep, and a later
  link's parameters regroup into an earlier link's, as in Khalil's ZZ₁R = ZZ₁ + m₂ l₁².

The identified π_b leaves the dependent and unidentifiable parameters free: :meth:`~
BaseParameters.standard_of` keeps those at a prior's (the URDF's) values.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

#: Relative tolerance of the rank decisions (column norms and residuals, columns at norm 1).
TOL = 1e-8
#: |β| below this is printed as no term of a base parameter's name.
NAME_EPS = 1e-10


@dataclass(frozen=True, eq=False)
class BaseParameters:
    """The base parameters of a stacked regressor's columns.

    Attributes
    ----------
    standard_names : tuple of str
        The columns' parameters (π's names).
    independent, dependent, unidentifiable : tuple of int
        Indices into π: kept, regrouped into the kept ones, and seen by no torque.
    beta : ndarray, (len(independent), len(dependent))
        π_b = π[independent] + β π[dependent].
    tolerance : float
        The relative tolerance the rank was decided with.
    """

    standard_names: tuple[str, ...]
    independent: tuple[int, ...]
    dependent: tuple[int, ...]
    unidentifiable: tuple[int, ...]
    beta: np.ndarray
    tolerance: float

    @property
    def count(self) -> int:
        """The number of base parameters (W's rank)."""
        return len(self.independent)

    @property
    def names(self) -> tuple[str, ...]:
        """Each base parameter as its combination, e.g. ``link1.I_xx + 0.01·link2.m``."""
        out = []
        for row, k in enumerate(self.independent):
            terms = [self.standard_names[k]]
            for col, d in enumerate(self.dependent):
                b = self.beta[row, col]
                if abs(b) > NAME_EPS:
                    sign = "−" if b < 0 else "+"
                    coefficient = "" if np.isclose(abs(b), 1.0, rtol=1e-12) else f"{abs(b):.6g}·"
                    terms.append(f"{sign} {coefficient}{self.standard_names[d]}")
            out.append(" ".join(terms))
        return tuple(out)

    def matrix(self) -> np.ndarray:
        """K (count × len(π)) with π_b = K π."""
        K = np.zeros((self.count, len(self.standard_names)))
        K[np.arange(self.count), list(self.independent)] = 1.0
        if self.dependent:
            K[:, list(self.dependent)] = self.beta
        return K

    def base_of(self, pi: Sequence[float]) -> np.ndarray:
        """π_b of standard parameters π."""
        return self.matrix() @ np.asarray(pi, float)

    def standard_of(self, base: Sequence[float], prior: Sequence[float]) -> np.ndarray:
        """The standard parameters with base parameters ``base`` that keep ``prior``'s values on
        the dependent and unidentifiable ones: π_ind = π_b − β π_dep(prior)."""
        base, pi = np.asarray(base, float), np.array(prior, float)
        if base.shape != (self.count,) or pi.shape != (len(self.standard_names),):
            raise ValueError(f"base must hold {self.count} values and prior "
                             f"{len(self.standard_names)}, got {base.shape} and {pi.shape}")
        dep = list(self.dependent)
        pi[list(self.independent)] = base - (self.beta @ pi[dep] if dep else 0.0)
        return pi


def stacked(regressor, *states) -> np.ndarray:
    """W: a regressor (a CasADi Function, e.g. ``(q, q̇, q̈) → Y`` or ``q̇ → Y_f``, n × p) at
    each row of its inputs' K × n arrays ``states``, stacked state by state: (K·n) × p, from
    one mapped call that writes into numpy's memory (a K × n row-major array is the map's
    n × K column-major input; converting a DM would cost twice the evaluation)."""
    states = [np.ascontiguousarray(np.atleast_2d(np.asarray(x, float))) for x in states]
    K = states[0].shape[0]
    rows, cols = regressor.size_out(0)
    symbols = regressor.sx_in() if regressor.is_a("SXFunction") else regressor.mx_in()
    dense = ca.Function("dense", symbols, [ca.densify(regressor(*symbols))])
    buffer, evaluate = dense.map(K).buffer()
    for i, x in enumerate(states):
        buffer.set_arg(i, memoryview(x))
    out = np.empty((K, cols, rows))                     # n × (K·p), column-major
    buffer.set_res(0, memoryview(out))
    evaluate()
    return out.transpose(0, 2, 1).reshape(K * rows, cols)


def base_parameters(W: np.ndarray, names: Sequence[str], *, tol: float = TOL) -> BaseParameters:
    """The base parameters of the stacked regressor ``W`` (rows: torques at many states,
    columns: the parameters ``names``); the module's docstring gives the method.

    Raises
    ------
    ValueError
        A ``W`` that is not a finite matrix with a column per name and at least as many rows
        (with fewer states than that, the rank says more about the states than the robot).
    """
    W = np.asarray(W, float)
    if (W.ndim != 2 or W.shape[1] != len(names) or W.shape[0] < W.shape[1]
            or not np.all(np.isfinite(W))):
        raise ValueError(f"W must be a finite matrix with a column per name ({len(names)}) "
                         f"and at least as many rows, got shape {W.shape}")
    norms = np.linalg.norm(W, axis=0)
    seen = norms > tol * max(norms.max(), np.finfo(float).tiny)
    unidentifiable = tuple(int(k) for k in np.flatnonzero(~seen))
    basis = np.zeros((W.shape[0], 0))
    independent, dependent = [], []
    for k in np.flatnonzero(seen):
        w = W[:, k] / norms[k]
        r = w - basis @ (basis.T @ w)
        r -= basis @ (basis.T @ r)                   # twice: Gram–Schmidt's loss of orthogonality
        if np.linalg.norm(r) > tol:
            independent.append(int(k))
            basis = np.column_stack([basis, r / np.linalg.norm(r)])
        else:
            dependent.append(int(k))
    beta = (np.linalg.lstsq(W[:, independent], W[:, dependent], rcond=None)[0] if dependent
            else np.zeros((len(independent), 0)))
    return BaseParameters(standard_names=tuple(names), independent=tuple(independent),
                          dependent=tuple(dependent), unidentifiable=unidentifiable, beta=beta,
                          tolerance=tol)
