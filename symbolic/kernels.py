"""Kernels: Functions that composites call instead of inlining (SX call nodes), built from the
signature of the Python function that writes their math.

A kernel (M, psi, psi_jac, the EKF's correct/propagate, a gain law, computed torque, the
plant's Euler–Maruyama substep, a control step …) is a ``casadi.Function`` built with
``never_inline``: an SX expression that calls it holds one call node, and the code generator
emits the kernel once per C file however often it is called. Each kernel is built once per
:class:`~symbolic.codegen.workspace.Workspace`, because the code generator shares a dependency only
when it is the same Function object.

A workspace with ``flat=True`` builds the same Functions with every kernel inlined. It serves
one purpose: the manifest's ``n_instructions`` (the scalar operations of the flat SX form,
comparable across versions and models) and the bench's flat baseline.

Rule for inlining, measured (valgrind instruction counts of the compiled C, see docs/model.md,
"How the generated code is shaped"): a kernel is inlined into its callers when its own flat
form has at most :data:`INLINE_MAX` SX instructions. A call copies the kernel's inputs and outputs
through the work vector; below ~700 instructions that costs more than the repeated code
(Phantom closed loop: 15.4 k machine instructions a sample with every kernel called,
8.5 k with this rule, 10.2 k for the flat code).

:func:`kernel` turns a function of SX symbols into its Function builder: the input names are
the function's parameter names, their shapes its annotations (:class:`Port`), so that each
port is named once.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import casadi as ca


class Workspace(Protocol):
    """What a kernel needs of the workspace it is built in
    (:class:`symbolic.codegen.workspace.Workspace` is the one the layers are given)."""

    n: int
    n_theta: int
    flat: bool

    def cached(self, key: tuple, build: Callable[[], Any]) -> Any: ...

#: Kernels with at most this many flat SX instructions are inlined into their callers.
INLINE_MAX = 700


def function(ws: Workspace, name, inputs, outputs, in_names, out_names, *, dense=True
             ) -> ca.Function:
    """A named kernel Function: a call node where called, unless ``ws`` is flat or the kernel
    small.

    ``cse`` (common-subexpression elimination) is on: it merges the repeated entries of
    symmetric products and the shared trigonometry of the dynamics (−19 % on the Phantom's
    control_step_lyapunov)."""
    # Dense outputs: a mapaccum over a sparse output writes its whole pattern into the C
    # (35,003 integers for a 1000-sample closed loop), a dense one three.
    outputs = [ca.densify(o) for o in outputs] if dense else outputs
    if ws.flat:
        return ca.Function(name, inputs, outputs, in_names, out_names, {"cse": True})
    fn = ca.Function(name, inputs, outputs, in_names, out_names,
                     {"cse": True, "never_inline": True})
    if fn.n_instructions() > INLINE_MAX:
        return fn
    # Small: rebuilt inlinable (cheap at this size; large kernels are built once).
    return ca.Function(name, inputs, outputs, in_names, out_names, {"cse": True})


def cached(builder):
    """Build ``builder(…, ws, …)`` once per workspace and argument values.

    The workspace is the argument named ``ws`` (positional or keyword); the cache lives in it.
    """
    @functools.wraps(builder)
    def wrapper(*args, **kwargs):
        ws = kwargs["ws"] if "ws" in kwargs else next(a for a in args if hasattr(a, "flat_view"))
        key = (builder.__module__, builder.__qualname__,
               tuple(None if a is ws else a for a in args),
               tuple(sorted((k, v) for k, v in kwargs.items() if k != "ws")))
        return ws.cached(key, lambda: builder(*args, **kwargs))

    return wrapper


@dataclass(frozen=True)
class Port:
    """The shape of a kernel input as a function of the workspace (and the kernel's options);
    ``symbol`` names its SX symbol where that differs from the port's name."""

    shape: Callable[..., tuple[int, int]]
    symbol: str | None = None

    def named(self, symbol: str) -> Port:
        return Port(self.shape, symbol)

    def sym(self, name: str, ws: Workspace, options: dict) -> ca.SX:
        rows, cols = self.shape(ws, **options)
        return ca.SX.sym(self.symbol or name, rows, cols)


def _accepts_options(shape):
    return lambda ws, **options: shape(ws)


SCALAR = Port(_accepts_options(lambda ws: (1, 1)))
JOINTS = Port(_accepts_options(lambda ws: (ws.n, 1)))                  # n
STATE = Port(_accepts_options(lambda ws: (2 * ws.n, 1)))               # x = [q; q̇], 2n
JOINT_MATRIX = Port(_accepts_options(lambda ws: (ws.n, ws.n)))         # n × n
STATE_MATRIX = Port(_accepts_options(lambda ws: (2 * ws.n, 2 * ws.n)))  # 2n × 2n
GAIN = Port(_accepts_options(lambda ws: (ws.n, 2 * ws.n)))             # [Kp Kd], n × 2n
THETA = Port(_accepts_options(lambda ws: (ws.n_theta, 1)))             # θ
FORCE_STATE = Port(_accepts_options(lambda ws: (3 * ws.n, 1)))         # [q; q̇; τ_ext], 3n
FORCE_MATRIX = Port(_accepts_options(lambda ws: (3 * ws.n, 3 * ws.n)))  # 3n × 3n


def kernel(*outputs: str, name: str | Callable[..., str] | None = None, dense: bool = True,
           plain: dict | None = None):
    """Decorate ``body(ws, port, …, *, option, …) -> outputs`` into its Function builder.

    ``builder(ws, **options)`` returns the Function, built once per workspace and options:
    its name is ``name`` (a string, ``name(ws, **options)``, or the body's name), its
    inputs are the body's positional parameters after ``ws`` — named as the parameters, shaped
    by their :class:`Port` annotations — and its outputs are named ``outputs``. The body stays
    callable on expressions as ``builder.expr(ws, …)``. ``plain``: build a plain
    ``ca.Function`` with these options instead of a kernel (:func:`function`).
    """
    def decorate(body):
        params = list(inspect.signature(body).parameters.values())[1:]
        hints = inspect.get_annotations(body, eval_str=True)
        ports = [p.name for p in params if p.kind is p.POSITIONAL_OR_KEYWORD]
        defaults = {p.name: p.default for p in params if p.kind is p.KEYWORD_ONLY}

        def build(ws, options):
            args = [hints[p].sym(p, ws, options) for p in ports]
            result = body(ws, *args, **options)
            result = list(result) if isinstance(result, tuple | list) else [result]
            label = name(ws, **options) if callable(name) else (name or body.__name__)
            if plain is not None:
                return ca.Function(label, args, result, ports, list(outputs), plain)
            return function(ws, label, args, result, ports, list(outputs), dense=dense)

        @functools.wraps(body)
        def builder(ws, **options):
            options = {**defaults, **options}     # one Function whether a default is spelt
            key = (body.__module__, body.__qualname__, tuple(sorted(options.items())))
            return ws.cached(key, lambda: build(ws, options))

        builder.expr = body
        builder.ports = tuple(ports)
        builder.outputs = tuple(outputs)
        return builder

    return decorate
