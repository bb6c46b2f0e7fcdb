"""Typed specs of what the control loops are built from: observers, gain laws, their ``ctrl``
keys, and the registry that holds them.

An observer or a gain law is one spec, registered once (:mod:`symbolic.control.registry`): it
supplies its math (callbacks on the symbols of one control step), its keys of the packed
scenario input ``ctrl`` (with scenario key, unit and default), and the Functions it adds to
the generated groups. Codegen, the manifest, the scenario schema and the CLI read the
registry, so a new observer is its math, one spec and one registration.
"""

from __future__ import annotations

import contextlib
import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

from itogen.symbolic.messages import NamesParameters

if TYPE_CHECKING:
    import casadi as ca


class CtrlShape(enum.Enum):
    """The shape of a ``ctrl`` entry, in terms of the joint count n."""

    SCALAR = "scalar"
    JOINTS = "one per joint"
    JOINT_MATRIX = "n × n"
    STATE_MATRIX = "2n × 2n"

    def size(self, n: int) -> int:
        return {CtrlShape.SCALAR: 1, CtrlShape.JOINTS: n, CtrlShape.JOINT_MATRIX: n * n,
                CtrlShape.STATE_MATRIX: 4 * n * n}[self]


#: The default of a STATE_MATRIX key that is the identity.
IDENTITY = "identity"


@dataclass(frozen=True)
class CtrlKey:
    """One entry of the packed scenario input ``ctrl``.

    Parameters
    ----------
    name : str
        Its name in the packed layout (the manifest's ``layouts.ctrl``).
    shape : CtrlShape
    unit : str
        Its unit, e.g. ``"rad/s"`` (empty when dimensionless).
    doc : str
        What it is, in a few words.
    scenario : str, optional
        Where a scenario file sets it, as ``table.key`` or ``key`` (None: not settable).
    rule : {"positive", "nonnegative", "energy"}, optional
        What the scenario value must be ("energy": a number > 0 or ``"matched"``).
    broadcast : bool
        A scenario may give one number for every joint (JOINTS keys); for a JOINT_MATRIX key,
        one number (× I), one per joint (the diagonal) or the matrix.
    default : float, str or list, optional
        Its value where neither the scenario file nor ``test-a.toml`` gives one.
    """

    name: str
    shape: CtrlShape
    unit: str
    doc: str
    scenario: str | None = None
    rule: str | None = None
    broadcast: bool = False
    default: Any = None


class StepSymbols(NamedTuple):
    """The inputs of one control step that observers and laws build on (SX), and ``p``, the
    entries of its packed ``ctrl`` by name."""

    z: ca.SX
    x_hat: ca.SX
    P: ca.SX
    aux: ca.SX
    x_d: ca.SX
    qddot_d: ca.SX
    tau_prev: ca.SX
    K_prev: ca.SX
    theta: ca.SX
    p: dict


class Correction(NamedTuple):
    """What an observer's correction at t_k gives: the estimate x̂⁺, its covariance, the
    observer's auxiliary state for the next sample, and 1 when the measurement was skipped."""

    x_post: ca.SX
    P_post: ca.SX
    aux_next: ca.SX
    skipped: ca.SX


@dataclass(frozen=True)
class ObserverSpec:
    """A state observer: its correction at t_k and its propagation to t_{k+1}.

    Parameters
    ----------
    name : str
        As scenarios and the CLI spell it.
    doc : str
    correct : callable
        ``correct(ws, step) -> Correction``.
    propagate : callable
        ``propagate(ws, step, x_post, P_post, tau) -> (x_next, P_next)`` with the torque τ_k
        held over the sample.
    ctrl : tuple of CtrlKey
        The ``ctrl`` keys it reads beyond the loop's own (dt, σ_w, r, τ_max).
    suffix : str
        Appended to a loop's name (``control_step_lyapunov_kb``).
    on_request : bool
        Generated only for models that ask (``GenerateOptions.observers``).
    laws : tuple of str, optional
        The laws whose loop gets this observer (default: every law that does not fix its own).
    choosable : bool
        A scenario or ``--observer`` may choose it (False: only a law that fixes it uses it).
    functions : callable, optional
        ``functions(ws) -> [ca.Function]``: its kernels in the generated ``observer`` group.
    variants : callable, optional
        ``variants(ws) -> [ca.Function]``: alternative forms generated after every observer's
        kernels (for comparison).
    """

    name: str
    doc: str
    correct: Callable[..., Correction]
    propagate: Callable[..., tuple]
    ctrl: tuple[CtrlKey, ...] = ()
    suffix: str = ""
    on_request: bool = False
    laws: tuple[str, ...] | None = None
    choosable: bool = True
    functions: Callable[..., list] | None = None
    variants: Callable[..., list] | None = None


@dataclass(frozen=True)
class LawSpec:
    """A feedback law: its gain [Kp Kd] at the corrected estimate, and its torque.

    Parameters
    ----------
    name : str
    doc : str
    gain : callable
        ``gain(ws, step, x_post) -> (K, guarded)``, K the n × 2n gain and ``guarded`` 1 when
        a guard kept the previous gain.
    torque : callable
        ``torque(ws, step, x_post, K) -> tau`` (unsaturated).
    ctrl : tuple of CtrlKey
        The ``ctrl`` keys it reads.
    observer : str, optional
        The observer this law always uses (the workbook's low-pass differentiator); None: the
        scenario's.
    functions : callable, optional
        ``functions(ws) -> [ca.Function]``: what it adds to the generated ``gain`` group.
    """

    name: str
    doc: str
    gain: Callable[..., tuple]
    torque: Callable[..., Any]
    ctrl: tuple[CtrlKey, ...] = ()
    observer: str | None = None
    functions: Callable[..., list] | None = None


class SpecError(NamesParameters, ValueError):
    """An unknown or inconsistent observer or law (one line)."""

    user_error = True


@dataclass
class Registry:
    """The observers and gain laws, in the order their loops are generated.

    ``loop_keys`` are the ``ctrl`` keys of the control loop itself; ``ctrl_order`` the packed
    order of the keys that generated code already relies on (its ABI: C callers pack ``ctrl``
    by the manifest) — keys of specs registered later follow them, in registration order.
    """

    loop_keys: tuple[CtrlKey, ...]
    ctrl_order: tuple[str, ...]
    #: The observer of a scenario or call that names none.
    default_observer: str = "cd-ekf"
    observers: dict[str, ObserverSpec] = field(default_factory=dict)
    laws: dict[str, LawSpec] = field(default_factory=dict)

    def register(self, spec: ObserverSpec | LawSpec) -> ObserverSpec | LawSpec:
        """Add an observer or a law (its name must be new); returns it."""
        table = self.observers if isinstance(spec, ObserverSpec) else self.laws
        if spec.name in self.observers or spec.name in self.laws:
            raise SpecError(f"{spec.name!r} is registered already")
        table[spec.name] = spec
        try:
            self._declared_keys()           # a key declared twice must be declared alike
        except SpecError:
            del table[spec.name]
            raise
        return spec

    def unregister(self, name: str) -> None:
        self.observers.pop(name, None)
        self.laws.pop(name, None)

    @contextlib.contextmanager
    def registered(self, *specs):
        """Within this block the registry also holds ``specs`` (e.g. a test's toy observer)."""
        for spec in specs:
            self.register(spec)
        try:
            yield self
        finally:
            for spec in specs:
                self.unregister(spec.name)

    def observer(self, name: str) -> ObserverSpec:
        if name not in self.observers:
            raise SpecError(f"unknown observer {name!r}; use one of "
                            f"{', '.join(self.observer_names())}")
        return self.observers[name]

    def law(self, name: str) -> LawSpec:
        if name not in self.laws:
            raise SpecError(f"unknown law {name!r}; use one of {', '.join(self.laws)}")
        return self.laws[name]

    def law_names(self) -> tuple[str, ...]:
        return tuple(self.laws)

    def observer_names(self) -> tuple[str, ...]:
        """The observers a scenario or ``--observer`` may choose."""
        return tuple(name for name, spec in self.observers.items() if spec.choosable)

    def pairs(self, law: LawSpec, obs: ObserverSpec) -> bool:
        """Whether ``law`` runs with ``obs``."""
        if law.observer is not None:
            return law.observer == obs.name
        return obs.choosable and (obs.laws is None or law.name in obs.laws)

    def loops(self, requested: tuple[str, ...] = ()) -> list[tuple[LawSpec, ObserverSpec]]:
        """The generated (law, observer) pairs: per observer (on-request ones only when
        ``requested``), each law it runs with, in registration order."""
        return [(law, obs) for obs in self.observers.values()
                if not obs.on_request or obs.name in requested
                for law in self.laws.values() if self.pairs(law, obs)]

    def resolve(self, law_name: str, observer_name: str | None = None
                ) -> tuple[LawSpec, ObserverSpec]:
        """The law and the observer it runs with: its own, when it fixes one, else
        ``observer_name`` (default: :attr:`default_observer`)."""
        law = self.law(law_name)
        if law.observer is not None:
            return law, self.observers[law.observer]
        obs = self.observer(observer_name or self.default_observer)
        if not self.pairs(law, obs):
            raise SpecError(f"the {law.name} law does not run with the {obs.name} observer")
        return law, obs

    @staticmethod
    def loop_suffix(law: LawSpec, obs: ObserverSpec) -> str:
        """``lyapunov_kb`` …: the name of a loop's Functions after ``control_step_``."""
        return law.name + obs.suffix

    def _declared_keys(self) -> dict[str, CtrlKey]:
        found: dict[str, CtrlKey] = {}
        specs = [*self.laws.values(), *self.observers.values()]
        for key in [*self.loop_keys, *(k for spec in specs for k in spec.ctrl)]:
            if found.setdefault(key.name, key) != key:
                raise SpecError(f"ctrl key {key.name!r} is declared twice, differently")
        return found

    def ctrl_keys(self) -> list[CtrlKey]:
        """Every ``ctrl`` key, in packed order (each declared once, or alike)."""
        found = self._declared_keys()
        missing = [name for name in self.ctrl_order if name not in found]
        if missing:
            raise SpecError(f"ctrl keys {', '.join(missing)} of the packed layout are "
                            "declared by no registered spec")
        rest = [k for name, k in found.items() if name not in self.ctrl_order]
        return [found[name] for name in self.ctrl_order] + rest
