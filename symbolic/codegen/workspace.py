"""The explicit workspace of a derivation: the built Functions of one model, and what to generate.

A :class:`~symbolic.dynamics.lagrangian.RobotModel` is the robot and does not change. Everything
built from it — its Functions, the kernels the composites call, the generated groups — lives in a
:class:`Workspace`, as Pinocchio keeps a constant ``Model`` beside its ``Data``. The code
generator shares a kernel between its callers only when it is the same Function object, so a
workspace builds each Function once; two workspaces never share one. A workspace is not
thread-safe: use one per thread (they are cheap, and nothing else is global).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from itogen.symbolic.control.loop_specs import Registry
from itogen.symbolic.control.registry import REGISTRY
from itogen.symbolic.dynamics.lagrangian import ModelError, RobotModel
from itogen.symbolic.stochastic import sde
from itogen.symbolic.stochastic.observers.cd_ekf import EKF_SCHEMES

if TYPE_CHECKING:
    import casadi as ca


@dataclass(frozen=True)
class GenerateOptions:
    """What is generated for a model beyond what every model gets.

    Parameters
    ----------
    observers : tuple of str
        Observers generated only when asked for (the registry marks them ``on_request``), e.g.
        ``("kalman-bucy",)``: its unrolled RK4 substeps are most of the generated C.
    sensitivity : bool
        Also generate the Chapter 5 error dynamics and mean-square-error functions.
    linearisation : {"exact", "chained"}
        How the Chapter 5 functions linearise the loop: CasADi's Jacobian of the whole sample
        (``"exact"``, the Phantom's), or the chain rule through each block's own Jacobian kernel
        (``"chained"``, for a URDF arm: 40 MB of C and 5 ms a sample for UR5 the exact way;
        ``symbolic.sensitivity.linearisation``).
    ekf_scheme : {"rosenbrock", "rk4", "rk4-exact"}
        How the EKF predicts: an L-stable Rosenbrock step (default), or the thesis's RK4 step
        with Φ by a series or exactly (docs/control.md, "Where itogen departs from its
        specification").
    """

    observers: tuple[str, ...] = ()
    sensitivity: bool = False
    linearisation: str = "exact"
    ekf_scheme: str = "rosenbrock"

    def __post_init__(self):
        object.__setattr__(self, "observers", tuple(self.observers))
        if self.linearisation not in ("exact", "chained"):
            raise ModelError(f"unknown linearisation={self.linearisation!r}; use 'exact' or "
                             "'chained'")
        if self.ekf_scheme not in EKF_SCHEMES:
            raise ModelError(f"unknown EKF scheme ekf_scheme={self.ekf_scheme!r}; use one of "
                             f"{', '.join(EKF_SCHEMES)}")


@dataclass(eq=False)
class Workspace:
    """The Functions built for one model, each built once, and what is generated for it.

    Parameters
    ----------
    model : RobotModel
        The robot.
    options : GenerateOptions
        What to generate beyond the default.
    flat : bool
        Build every kernel inlined where it is called (the flat SX form that the manifest's
        ``n_instructions`` counts), instead of as a call node.
    registry : Registry, optional
        The observers and gain laws to build loops from (default: the built-in registry).
    """

    model: RobotModel
    options: GenerateOptions = field(default_factory=GenerateOptions)
    flat: bool = False
    registry: Registry = field(default_factory=lambda: REGISTRY)
    _cache: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self):
        for name in self.options.observers:
            spec = self.registry.observer(name)
            if not spec.on_request:
                raise ModelError(f"observer {name!r} is generated for every model; "
                                 "GenerateOptions.observers lists the ones generated on request")

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.model.n

    @property
    def n_theta(self) -> int:
        """Number of physical parameters θ."""
        return len(self.model.param_names)

    def cached(self, key: tuple, build: Callable[[], Any]) -> Any:
        """``build()`` the first time ``key`` is asked for, the same object after that."""
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]

    def flat_view(self) -> Workspace:
        """The same model and options with every kernel inlined (its own Functions)."""
        if self.flat:
            return self
        return self.cached(("flat view",), lambda: replace(self, flat=True))

    def function(self, name: str) -> ca.Function:
        """One of the model's own Functions, θ last: ``M``, ``N``, ``energy``, ``C``,
        ``friction_jac`` (:meth:`RobotModel.function_builders`), or of its stochastic model:
        ``psi``, ``psi_jac``, ``G``, ``psi_implicit`` (:data:`symbolic.stochastic.sde.BUILDERS`)."""
        builders = {**self.model.function_builders(), **sde.BUILDERS}
        if name not in builders:
            raise KeyError(f"model {self.model.name!r} has no function {name!r}; "
                           f"known: {', '.join(builders)}")
        return self.cached(("model function", name), lambda: builders[name](self))

    def generated_loops(self):
        """The (law, observer) specs whose control loop is generated for this workspace."""
        return self.registry.loops(self.options.observers)
