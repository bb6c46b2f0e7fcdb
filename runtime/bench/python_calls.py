"""Generated functions called from Python beside Pinocchio on the same URDF, in one run.

Single calls: ``psi`` against ``aba``, ``M`` against ``crba``, ``psi_jac`` against
``computeABADerivatives``, the joint-torque regressor (friction columns included) against
``computeJointTorqueRegressor``, each from a Python loop over the same random states, as a user
would call them. Pinocchio is given its best case: the joint damping our ``psi`` includes is
taken off τ before its timed loop, its CRBA fills only M's upper triangle, and its
derivatives leave the damping out. The batch: ``psi.batch`` over N states against the rate of
that Python loop over ``aba``, on one thread and on every core (``gen.batch``: runs of the
states on threads, the GIL released). ``psi`` through the ctypes fallback is timed too.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

from itogen.runtime.core.fastcall import FastFunction
from itogen.runtime.core.loader import load
from itogen.runtime.core.threads import threads_available

#: The single-call pairs: (our function, Pinocchio's, the figure's name).
PAIRS = (("psi", "aba", "psi_to_aba_python"), ("M", "crba", "M_to_crba_python"),
         ("psi_jac", "computeABADerivatives", "psi_jac_to_aba_derivatives_python"),
         ("full_regressor", "computeJointTorqueRegressor", "regressor_to_pin_regressor_python"))


def _per_call_us(loop, calls: int, repeats: int) -> float:
    """The median over ``repeats`` of ``loop()``'s time per call [µs]."""
    def once():
        t = time.perf_counter()
        loop()
        return (time.perf_counter() - t) / calls * 1e6

    return statistics.median(once() for _ in range(repeats))


def python_calls(folder: Path, urdf: Path, *, calls: int, repeats: int,
                 batch: int = 100_000, cache_dir: Path | None = None) -> dict:
    """The figures above for the generated ``folder`` of ``urdf`` (Pinocchio's and the ratios
    None where it is not installed: only ours are timed), its C compiled into or found in
    ``cache_dir`` (as :func:`~runtime.core.loader.load` takes it)."""
    gen = load(folder, require_compiled=True, cache_dir=cache_dir)
    rng = np.random.default_rng(0)
    q = rng.uniform(np.maximum(gen.manifest["q_lower"], -np.pi),
                    np.minimum(gen.manifest["q_upper"], np.pi), size=(calls, gen.n))
    v, tau = rng.uniform(-1, 1, (calls, gen.n)), rng.uniform(-1, 1, (calls, gen.n))
    a = rng.uniform(-1, 1, (calls, gen.n))
    x, theta = np.hstack([q, v]), gen.theta_nominal
    ours = {name: gen.fast(name) for name, _, _ in PAIRS}
    loops = {"psi": lambda: [ours["psi"](x[k], tau[k], theta) for k in range(calls)],
             "M": lambda: [ours["M"](q[k], theta) for k in range(calls)],
             "psi_jac": lambda: [ours["psi_jac"](x[k], tau[k], theta) for k in range(calls)],
             "full_regressor": lambda: [ours["full_regressor"](q[k], v[k], a[k])
                                        for k in range(calls)]}
    ctypes_psi = FastFunction(gen.library_for("psi"), gen.psi, use_extension=False)
    out = {"python_call_backend": ours["psi"].backend,
           "psi_ctypes_python_us": _per_call_us(
               lambda: [ctypes_psi(x[k], tau[k], theta) for k in range(calls)],
               calls, repeats)}
    try:
        import pinocchio as pin
    except ImportError:
        pin = None
    if pin is not None:
        pm = pin.buildModelFromUrdf(str(urdf))
        data = pm.createData()
        undamped = tau - pm.damping * v         # our psi's damping, off Pinocchio's clock
        loops |= {
            "aba": lambda: [pin.aba(pm, data, q[k], v[k], undamped[k]) for k in range(calls)],
            "crba": lambda: [pin.crba(pm, data, q[k]) for k in range(calls)],
            "computeABADerivatives": lambda: [
                pin.computeABADerivatives(pm, data, q[k], v[k], undamped[k])
                for k in range(calls)],
            "computeJointTorqueRegressor": lambda: [
                pin.computeJointTorqueRegressor(pm, data, q[k], v[k], a[k])
                for k in range(calls)]}
    # Interleaved: each round times every loop once, so a load that comes and goes on a shared
    # machine weighs on ours and Pinocchio's alike; the median round of each.
    rounds = [{name: _per_call_us(loop, calls, 1) for name, loop in loops.items()}
              for _ in range(repeats)]
    for name in (*(mine for mine, _, _ in PAIRS), *(theirs for _, theirs, _ in PAIRS)):
        out[f"{name}_python_us"] = (statistics.median(r[name] for r in rounds)
                                    if name in loops else None)
    for mine, theirs, figure in PAIRS:
        out[figure] = (out[f"{mine}_python_us"] / out[f"{theirs}_python_us"]
                       if pin is not None else None)
    X, T = np.tile(x, (batch // calls + 1, 1))[:batch], np.tile(tau, (batch // calls + 1, 1))[
        :batch]
    psi = ours["psi"]
    psi.batch(X[:calls], T[:calls], theta)                       # warm
    seconds = statistics.median(_timed(lambda: psi.batch(X, T, theta)) for _ in range(repeats))
    out["psi_batch_states_per_s"] = batch / seconds
    threads = threads_available()
    gen.batch("psi", X[:calls], T[:calls], theta, threads=threads)     # the threads' kernels
    seconds = statistics.median(_timed(lambda: gen.batch("psi", X, T, theta, threads=threads))
                                for _ in range(repeats))
    out["batch_threads"] = threads
    out["psi_batch_all_cores_states_per_s"] = batch / seconds
    out["psi_batch_all_cores_to_one"] = out["psi_batch_all_cores_states_per_s"] / out[
        "psi_batch_states_per_s"]
    out["psi_batch_to_aba_python_loop"] = (
        out["psi_batch_states_per_s"] * out["aba_python_us"] * 1e-6 if pin is not None else None)
    return out


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t
