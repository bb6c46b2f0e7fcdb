"""Euler–Lagrange derivation of M(q) and N(q, qdot) from T, V and viscous friction (eq. 4.1).

A :class:`RobotModel` is built from three plain functions written once over a math namespace
(:mod:`symbolic.dynamics.algebra`): ``kinetic(m, q, qdot, theta)``, ``potential(m, q, theta)`` and
optionally ``friction(m, q, qdot, theta)``. The CasADi side gives the Functions that are
generated to C; the sympy side is derived independently and serves LaTeX and cross-checks.
Physical parameters θ are symbols, so every derived Function takes θ as its last input.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from itogen.symbolic import kernels
from itogen.symbolic.dynamics.algebra import CASADI, MathNamespace, sympy_namespace
from itogen.symbolic.messages import NamesParameters

if TYPE_CHECKING:
    import sympy as sp

KineticFn = Callable[[MathNamespace, list, list, list], Any]
PotentialFn = Callable[[MathNamespace, list, list], Any]
FrictionFn = Callable[[MathNamespace, list, list, list], Sequence[Any]]

#: Number of joint configurations at which a new model's M(q) is checked.
N_SPD_SAMPLES = 64


class ModelError(NamesParameters, ValueError):
    """A robot model is malformed or physically invalid (e.g. M(q) not positive definite)."""

    #: The CLI reports errors so marked in one line (exit 2) instead of a traceback.
    user_error = True


@dataclass(frozen=True)
class SympyDerivation:
    """The same Lagrangian differentiated by sympy, independently of CasADi."""

    q: list
    qdot: list
    theta: list
    T: Any
    V: Any
    M: sp.Matrix
    N: sp.Matrix

    def latex(self, expr) -> str:
        """LaTeX of ``expr`` with q̇ printed as ``\\dot{q}``."""
        import sympy as sp

        names = {v: rf"\dot{{q}}_{{{v.name.split('_', 1)[1]}}}" for v in self.qdot}
        return sp.latex(expr, symbol_names=names)


@dataclass(frozen=True, eq=False)
class RobotModel:
    """A robot written once as energies; M, N and the stochastic drift are derived.

    Parameters
    ----------
    name : str
        Model name; also the folder name under ``generated/``.
    n : int
        Number of joints.
    param_names : sequence of str
        Names of the physical parameters θ, in order.
    param_nominal : array_like
        Nominal θ.
    kinetic, potential, friction : callable
        ``kinetic(m, q, qdot, theta)`` → T [J], ``potential(m, q, theta)`` → V [J],
        ``friction(m, q, qdot, theta)`` → generalised friction force [N·m] (optional), each a
        function of a :class:`~symbolic.dynamics.algebra.MathNamespace` and lists of scalars.
    param_halfwidth : array_like, optional
        ± half-widths of θ (zeros when not given).
    q_lower, q_upper : array_like, optional
        Joint range [rad] in which the model is valid; M(q) is checked there
        (default ±π).
    description : str
        One line shown by ``itogen derive`` and in the report.
    joint_labels : sequence of str, optional
        Joint subscripts for printing (default ``1…n``; the Phantom's are ``1, 3``).

    The model is constant (a frozen dataclass). The Functions built from it live in a
    :class:`~symbolic.codegen.workspace.Workspace`, with what to generate for it.
    """

    name: str
    n: int
    param_names: Sequence[str]
    param_nominal: Any
    kinetic: KineticFn
    potential: PotentialFn
    friction: FrictionFn | None = None
    param_halfwidth: Any = None
    q_lower: Any = None
    q_upper: Any = None
    description: str = ""
    joint_labels: Sequence[str] | None = None
    #: ``dynamics(q, qdot, theta) -> (M, bias)`` in SX by other means than Euler–Lagrange
    #: (the URDF path's CRBA and RNEA); N = bias + friction. T and V still give the energy
    #: function and the independent sympy twin.
    dynamics: Callable | None = None
    #: ``inverse_dynamics(q, qdot, qddot, theta) -> tau`` in SX (the URDF path's RNEA plus
    #: damping), when cheaper to differentiate than M q̈ + N: psi_jac then comes from
    #: ∂F/∂x = −M⁻¹ ∂ID(q, q̇, q̈ = F)/∂x (see :func:`symbolic.stochastic.sde.psi_jac_function`).
    inverse_dynamics: Callable | None = None
    #: ``forward_dynamics(q, qdot, tau, theta) -> qddot`` in SX, M⁻¹(τ − N) without M (the
    #: URDF path's articulated-body algorithm); None: psi solves with M by LDLᵀ.
    forward_dynamics: Callable | None = None
    #: Extra manifest entries (a URDF's joint names, file hash, effort limits).
    manifest_extra: dict = field(default_factory=dict)
    #: ``link_pose(link, q) -> (R, p)`` in SX: a named link frame's world orientation and
    #: origin (a URDF's forward kinematics); ``link_names`` are the links it knows.
    link_pose: Callable | None = None
    link_names: Sequence[str] = ()
    #: ``regressor() -> ca.Function`` (q, q̇, q̈) → W, built when called: a URDF's full
    #: joint-torque regressor [Y | Y_f], τ = W p (:mod:`symbolic.dynamics.regressor`).
    regressor: Callable | None = None

    def __post_init__(self):
        normalise = functools.partial(object.__setattr__, self)   # frozen: set once, here
        normalise("param_names", tuple(self.param_names))
        normalise("param_nominal", np.asarray(self.param_nominal, dtype=float).reshape(-1))
        p = len(self.param_names)
        if self.param_nominal.shape != (p,):
            raise ModelError(
                f"model {self.name!r}: {p} parameter names but {self.param_nominal.size} "
                "nominal values"
            )
        hw = np.zeros(p) if self.param_halfwidth is None else self.param_halfwidth
        normalise("param_halfwidth", np.asarray(hw, dtype=float).reshape(-1))
        if self.param_halfwidth.shape != (p,) or np.any(self.param_halfwidth < 0):
            raise ModelError(f"model {self.name!r}: param_halfwidth must be {p} values ≥ 0")
        lo = -np.pi * np.ones(self.n) if self.q_lower is None else self.q_lower
        hi = np.pi * np.ones(self.n) if self.q_upper is None else self.q_upper
        normalise("q_lower", np.asarray(lo, dtype=float).reshape(self.n))
        normalise("q_upper", np.asarray(hi, dtype=float).reshape(self.n))
        labels = range(1, self.n + 1) if self.joint_labels is None else self.joint_labels
        normalise("joint_labels", tuple(str(label) for label in labels))
        normalise("_sx", self._derive())
        self._check_mass_matrix()

    # -- derivation ------------------------------------------------------------------------

    def _derive(self):
        n = self.n
        q = ca.SX.sym("q", n)
        qdot = ca.SX.sym("qdot", n)
        theta = ca.SX.sym("theta", len(self.param_names))
        qs, qds, ths = ca.vertsplit(q), ca.vertsplit(qdot), ca.vertsplit(theta)
        try:
            T = ca.SX(self.kinetic(CASADI, qs, qds, ths))
            V = ca.SX(self.potential(CASADI, qs, ths))
            D = (ca.SX.zeros(n) if self.friction is None
                 else ca.vertcat(*self.friction(CASADI, qs, qds, ths)))
        except Exception as exc:  # a user's model file: name the model, keep the cause
            raise ModelError(f"model {self.name!r}: building T, V failed: {exc}") from exc
        if T.shape != (1, 1) or V.shape != (1, 1) or D.shape != (n, 1):
            raise ModelError(f"model {self.name!r}: T and V must be scalars, friction {n} values")
        if self.dynamics is not None:
            M, bias = self.dynamics(q, qdot, theta)
            return dict(q=q, qdot=qdot, theta=theta, T=T, V=V, D=D, M=ca.densify(M), N=bias + D)
        M = ca.densify(ca.hessian(T, qdot)[0])
        if ca.depends_on(M, qdot):
            raise ModelError(f"model {self.name!r}: T is not of the form ½ qdotᵀ M(q) qdot")
        # Eq. (4.1): N = Ṁ qdot − ∂T/∂q + ∂V/∂q + D qdot, with Ṁ qdot = (∂(M qdot)/∂q) qdot.
        Mdot_qdot = ca.jtimes(M @ qdot, q, qdot)
        N = Mdot_qdot - ca.gradient(T, q) + ca.gradient(V, q) + D
        return dict(q=q, qdot=qdot, theta=theta, T=T, V=V, D=D, M=M, N=N)

    @cached_property
    def sx(self) -> dict:
        """The SX symbols and expressions: q, qdot, theta, T, V, D, M, N."""
        return dict(self._sx)

    def function_builders(self) -> dict[str, Callable]:
        """The model's own Functions by name, each ``builder(ws) -> ca.Function`` θ last
        (:meth:`symbolic.codegen.workspace.Workspace.function` builds each once per workspace).

        ``M(q, theta)``, ``N(q, qdot, theta)``, ``energy(q, qdot, theta) -> (T, V)``,
        ``C(q, qdot, theta) -> (C, Mdot)`` (Christoffel Coriolis matrix) and
        ``friction_jac(q, qdot, theta)``. M, N and friction_jac are kernels
        (:mod:`symbolic.kernels`): called on SX they make call nodes, unless the workspace is
        flat. The stochastic model's psi, psi_jac and G build on them
        (:data:`symbolic.stochastic.sde.BUILDERS`).
        """
        return {"M": self._function_M, "N": self._function_N,
                "energy": lambda ws: self._function_energy(),
                "C": lambda ws: self._function_C(),
                "friction_jac": self._function_friction_jac}

    def _function_M(self, ws):
        s = self._sx
        return kernels.function(ws, "M", [s["q"], s["theta"]], [s["M"]], ["q", "theta"], ["M"])

    def _function_N(self, ws):
        s = self._sx
        return kernels.function(ws, "N", [s["q"], s["qdot"], s["theta"]], [s["N"]],
                                ["q", "qdot", "theta"], ["N"])

    def _function_friction_jac(self, ws):
        """``friction_jac(q, qdot, theta)``: ∂(friction)/∂q̇ [N·m·s/rad], the damping a step
        takes implicitly (structurally zero for a model without friction)."""
        s = self._sx
        return kernels.function(ws, "friction_jac", [s["q"], s["qdot"], s["theta"]],
                                [ca.jacobian(s["D"], s["qdot"])], ["q", "qdot", "theta"],
                                ["D_qdot"], dense=False)

    def _function_energy(self):
        s = self._sx
        return ca.Function("energy", [s["q"], s["qdot"], s["theta"]], [s["T"], s["V"]],
                           ["q", "qdot", "theta"], ["T", "V"])

    def _function_C(self):
        """Christoffel-symbol Coriolis matrix: C qdot + ∂V/∂q + D = N, Ṁ − 2C skew."""
        s = self._sx
        q, qdot, M = s["q"], s["qdot"], s["M"]
        n = self.n
        dM = [ca.jacobian(M[:, j], q) for j in range(n)]  # dM[j][k, i] = ∂M_kj/∂q_i
        C = ca.SX.zeros(n, n)
        for k in range(n):
            for j in range(n):
                C[k, j] = sum(0.5 * (dM[j][k, i] + dM[i][k, j] - dM[j][i, k]) * qdot[i]
                              for i in range(n))
        Mdot = ca.reshape(ca.jtimes(ca.vec(M), q, qdot), n, n)
        return ca.Function("C", [q, qdot, s["theta"]], [C, Mdot],
                           ["q", "qdot", "theta"], ["C", "Mdot"])

    # -- numpy conveniences ----------------------------------------------------------------

    def _theta(self, theta):
        return self.param_nominal if theta is None else np.asarray(theta, dtype=float)

    def _numeric(self, name: str) -> ca.Function:
        """M or N as a plain Function for numpy evaluation (built per call: no cache here)."""
        s = self._sx
        inputs = [s["q"], s["theta"]] if name == "M" else [s["q"], s["qdot"], s["theta"]]
        return ca.Function(name, inputs, [s[name]])

    def M(self, q, theta=None) -> np.ndarray:
        """Mass matrix M(q) [kg·m²] as an (n, n) array; nominal θ when None."""
        return np.array(self._numeric("M")(q, self._theta(theta)))

    def N(self, q, qdot, theta=None) -> np.ndarray:
        """N(q, qdot) [N·m] as an (n,) array; nominal θ when None."""
        return np.array(self._numeric("N")(q, qdot, self._theta(theta))).reshape(-1)

    # -- checks and identity ---------------------------------------------------------------

    def sample_q(self, count: int, seed: int = 0) -> np.ndarray:
        """``count`` joint configurations drawn uniformly in the model's range, (count, n)."""
        rng = np.random.default_rng(seed)
        return rng.uniform(self.q_lower, self.q_upper, size=(count, self.n))

    def _check_mass_matrix(self):
        """M(q) symmetric positive definite at sampled q, else :class:`ModelError`."""
        Q = self.sample_q(N_SPD_SAMPLES)
        Mf = self._numeric("M").map(N_SPD_SAMPLES)
        Ms = np.array(Mf(Q.T, self.param_nominal)).reshape(self.n, N_SPD_SAMPLES, self.n)
        Ms = Ms.transpose(1, 0, 2)  # (K, n, n)
        asym = np.abs(Ms - Ms.transpose(0, 2, 1)).max(axis=(1, 2))
        scale = np.abs(Ms).max(axis=(1, 2)) + 1e-300
        eig_min = np.linalg.eigvalsh((Ms + Ms.transpose(0, 2, 1)) / 2)[:, 0]
        bad = np.flatnonzero(~np.isfinite(eig_min) | (eig_min <= 0) | (asym > 1e-12 * scale))
        if bad.size:
            k = bad[0]
            raise ModelError(
                f"model {self.name!r}: M(q) is not symmetric positive definite at "
                f"q = {np.array2string(Q[k], precision=4)} (smallest eigenvalue "
                f"{eig_min[k]:.3g}, asymmetry {asym[k]:.3g})"
            )

    @cached_property
    def model_hash(self) -> str:
        """sha256 of the serialized symbolic M, V, friction and the parameter values."""
        s = self._sx
        f = ca.Function("model", [s["q"], s["qdot"], s["theta"]], [s["M"], s["V"], s["D"]])
        h = hashlib.sha256(f.serialize().encode())
        h.update(repr((self.name, self.param_names, self.param_nominal.tolist(),
                       self.param_halfwidth.tolist())).encode())
        return h.hexdigest()

    # -- the independent sympy derivation --------------------------------------------------

    @cached_property
    def sympy(self) -> SympyDerivation:
        """Differentiate the same T, V, friction with sympy (independent of CasADi)."""
        import sympy as sp

        n = self.n
        q = [sp.Symbol(f"q_{j}", real=True) for j in self.joint_labels]
        qdot = [sp.Symbol(f"qdot_{j}", real=True) for j in self.joint_labels]
        theta = [sp.Symbol(_latex_name(p), real=True) for p in self.param_names]

        def exact(expr):  # 0.5 written in a model source becomes 1/2
            return sp.nsimplify(sp.sympify(expr), rational=True)

        SYMPY = sympy_namespace()
        T = exact(self.kinetic(SYMPY, q, qdot, theta))
        V = exact(self.potential(SYMPY, q, theta))
        D = (sp.zeros(n, 1) if self.friction is None
             else sp.Matrix([exact(f) for f in self.friction(SYMPY, q, qdot, theta)]))
        M = sp.hessian(T, qdot)
        # Eq. (4.1), by the chain rule d/dt (∂T/∂qdot) = Σ_j ∂(∂T/∂qdot)/∂q_j qdot_j (+ M qddot).
        p = sp.Matrix([sp.diff(T, v) for v in qdot])
        N = sp.Matrix([
            sum(sp.diff(p[i], q[j]) * qdot[j] for j in range(n)) - sp.diff(T, q[i])
            + sp.diff(V, q[i]) + D[i]
            for i in range(n)
        ])
        return SympyDerivation(q=q, qdot=qdot, theta=theta, T=T, V=V, M=M, N=N)

    def sympy_functions(self):
        """``(M(q, theta), N(q, qdot, theta))`` as numpy callables from the sympy derivation."""
        import sympy as sp

        d = self.sympy
        M = sp.lambdify((d.q, d.theta), d.M, modules="numpy")
        N = sp.lambdify((d.q, d.qdot, d.theta), d.N, modules="numpy")
        return M, N


def _latex_name(param: str) -> str:
    """``alpha1`` → ``alpha_1`` so sympy prints α₁; other names unchanged."""
    head = param.rstrip("0123456789")
    tail = param[len(head):]
    return f"{head}_{tail}" if head and tail else param
