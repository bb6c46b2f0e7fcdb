"""Kernels: Functions that composites call instead of inlining (SX call nodes, issue 9).

A kernel (M, psi, psi_jac, the EKF's correct/propagate, a gain law, computed torque, the
plant's Euler–Maruyama substep, a control step …) is a ``casadi.Function`` built with
``never_inline``: an SX expression that calls it holds one call node, and the code generator
emits the kernel once per C file however often it is called. Each kernel is built once per
model object (:func:`cached`), because the code generator shares a dependency only when it is
the same Function object.

:func:`flat` builds the same Functions with every kernel inlined — the form generated before
issue 9. It serves one purpose: the manifest's ``n_instructions`` (the scalar operations of
the flat SX form, comparable across versions and models) and the bench's flat baseline.

Rule for inlining, measured (valgrind instruction counts of the compiled C, see the README's
"Regenerating" section): a kernel is inlined into its callers when its own flat form has at
most :data:`INLINE_MAX` SX instructions. A call copies the kernel's inputs and outputs
through the work vector; below ~700 instructions that costs more than the repeated code
(Phantom closed loop: 15.4 k machine instructions a sample with every kernel called,
8.5 k with this rule, 10.2 k for the flat code generated before).
"""

from __future__ import annotations

import contextlib
import functools

import casadi as ca

#: Kernels with at most this many flat SX instructions are inlined into their callers.
INLINE_MAX = 700

_flat_depth = 0


@contextlib.contextmanager
def flat():
    """Within this block, kernels built anew are inlined where called (the flat form)."""
    global _flat_depth
    _flat_depth += 1
    try:
        yield
    finally:
        _flat_depth -= 1


def is_flat() -> bool:
    return _flat_depth > 0


def function(name, inputs, outputs, in_names, out_names, *, dense=True) -> ca.Function:
    """A named kernel Function: a call node where called, unless flat or small.

    ``cse`` (common-subexpression elimination) is on: it merges the repeated entries of
    symmetric products and the shared trigonometry of the dynamics (−19 % on the Phantom's
    control_step_lyapunov)."""
    # Dense outputs: a mapaccum over a sparse output writes its whole pattern into the C
    # (35,003 integers for a 1000-sample closed loop), a dense one three.
    outputs = [ca.densify(o) for o in outputs] if dense else outputs
    if is_flat():
        return ca.Function(name, inputs, outputs, in_names, out_names, {"cse": True})
    fn = ca.Function(name, inputs, outputs, in_names, out_names,
                     {"cse": True, "never_inline": True})
    if fn.n_instructions() > INLINE_MAX:
        return fn
    # Small: rebuilt inlinable (cheap at this size; large kernels are built once).
    return ca.Function(name, inputs, outputs, in_names, out_names, {"cse": True})


def cached(builder):
    """Build ``builder(…, model, …)`` once per model, argument values and flat/structured mode.

    The model is the argument named ``model`` (positional or keyword); the cache lives on it.
    """
    @functools.wraps(builder)
    def wrapper(*args, **kwargs):
        model = kwargs["model"] if "model" in kwargs else next(
            a for a in args if hasattr(a, "param_names"))
        key = (builder.__module__, builder.__qualname__, is_flat(),
               tuple(None if a is model else a for a in args),
               tuple(sorted((k, v) for k, v in kwargs.items() if k != "model")))
        store = model.__dict__.setdefault("_kernel_cache", {})
        if key not in store:
            store[key] = builder(*args, **kwargs)
        return store[key]

    return wrapper

