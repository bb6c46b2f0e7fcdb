"""The Python call path into the generated C (``runtime.core.fastcall``): the extension's C
``__call__`` and the ctypes fallback equal the CasADi Function, ``out=`` writes into the
arrays given, a batch of N states equals N calls, whatever the layout of what is passed."""

from __future__ import annotations

import numpy as np
import pytest

import itogen
from itogen.runtime.core.compile import compiler
from itogen.runtime.core.fastcall import FastFunction, VMFunction, extension

pytestmark = pytest.mark.skipif(compiler() is None, reason="needs a C compiler")

#: dynamics (vector ports, a sparse output), the EKF's propagation (matrix in and out, scalar
#: inputs), the slave's error model (matrix inputs, two matrix outputs).
CASES = ["psi", "M", "psi_jac", "ekf_propagate", "slave_error_model"]
BACKENDS = [True, False]


@pytest.fixture(scope="module")
def gen():
    return itogen.load("phantom_omni", require_compiled=True)


def _states(fn, gen, count, rng):
    """``count`` random states of each input: a per-state array for the vector and matrix
    ports, one shared θ, one shared scalar for ``dt``-like ports."""
    args = []
    for i in range(fn.n_in()):
        name, shape = fn.name_in(i), fn.sparsity_in(i).shape
        if name == "theta":
            args.append(gen.theta_nominal)
        elif shape == (1, 1):
            args.append(float(rng.uniform(1e-3, 1e-2)))
        elif shape[1] == 1:
            args.append(rng.uniform(-0.8, 0.8, (count, shape[0])))
        else:
            a = rng.uniform(-0.8, 0.8, (count, *shape))
            args.append(a @ np.swapaxes(a, 1, 2) if shape[0] == shape[1] else a)  # SPD P
    return args


def _one(args, k, fn):
    return [a[k] if np.ndim(a) == (0 if fn.sparsity_in(i).shape == (1, 1) else
                                   1 if fn.sparsity_in(i).shape[1] == 1 else 2) + 1 else a
            for i, a in enumerate(args)]


def _expected(fn, args):
    return [np.array(o) for o in fn.call([np.asarray(a, float) for a in args])]


def _close(got, expected):
    expected = expected.ravel() if expected.shape[1] == 1 else expected
    assert got.shape == expected.shape
    assert np.max(np.abs(got - expected), initial=0) <= 1e-13 * max(np.max(np.abs(expected)),
                                                                   1.0)


@pytest.mark.parametrize("use_extension", BACKENDS)
@pytest.mark.parametrize("name", CASES)
def test_one_call_equals_casadi(gen, name, use_extension):
    """A call by position, by name, and into ``out=`` arrays: CasADi's numbers to 1e-13; the
    sparse output of psi_jac comes back dense with its structural zeros."""
    fn = getattr(gen, name)
    fast = FastFunction(gen.library_for(name), fn, use_extension=use_extension)
    if use_extension and extension() is None:
        pytest.skip("the call extension does not build here (no Python.h)")
    assert fast.backend == ("extension" if use_extension else "ctypes")
    args = _one(_states(fn, gen, 1, np.random.default_rng(CASES.index(name))), 0, fn)
    expected = _expected(fn, args)
    for got, e in zip(fast(*args), expected):
        _close(got, e)
    by_name = fast(**dict(zip(fast.in_names, args)))
    assert list(by_name) == list(fast.out_names)
    out = [np.empty(e.shape[0] if e.shape[1] == 1 else e.shape, order="F") for e in expected]
    returned = fast(*args, out=out)
    assert all(r is o for r, o in zip(returned, out))
    for got, e in zip(out, expected):
        _close(got, e)


@pytest.mark.parametrize("use_extension", BACKENDS)
@pytest.mark.parametrize("name", CASES)
def test_a_batch_equals_its_calls(gen, name, use_extension):
    """N states in one call equal N calls (C- and Fortran-ordered state arrays, shared θ and
    scalars), and the CasADi map of the VM fallback gives the same."""
    fn = getattr(gen, name)
    fast = FastFunction(gen.library_for(name), fn, use_extension=use_extension)
    count = 9
    args = _states(fn, gen, count, np.random.default_rng(10 + CASES.index(name)))
    batch = fast.batch(*args)
    fortran = fast.batch(*[np.asfortranarray(a) if isinstance(a, np.ndarray) and a.ndim > 1
                           else a for a in args])
    vm = VMFunction(fn).batch(*args)
    for k in range(count):
        for j, e in enumerate(_expected(fn, _one(args, k, fn))):
            _close(batch[j][k], e)
            _close(fortran[j][k], e)
            _close(vm[j][k], e)


@pytest.mark.parametrize("layout", ["state-major", "C", "F"])
def test_a_batch_writes_into_out(gen, layout):
    """``batch(..., out=)`` fills the arrays given and returns them, whatever their memory
    layout (written in place where it is the C's, else copied in); None skips an output."""
    fn = gen.ekf_propagate
    fast = gen.fast("ekf_propagate")
    count = 5
    args = _states(fn, gen, count, np.random.default_rng(3))
    x_out = np.empty((count, 4))
    P_out = {"state-major": np.empty((count, 4, 4)).swapaxes(1, 2),
             "C": np.empty((count, 4, 4)), "F": np.empty((count, 4, 4), order="F")}[layout]
    returned = fast.batch(*args, out=[x_out, P_out])
    assert returned[0] is x_out and returned[1] is P_out
    fresh = fast.batch(*args)
    assert np.array_equal(x_out, fresh[0]) and np.array_equal(P_out, fresh[1])
    skipped = fast.batch(*args, out=[None, np.zeros((count, 4, 4))])
    assert skipped[0] is None and np.array_equal(skipped[1], fresh[1])


def test_what_the_c_call_does_not_take_is_converted(gen):
    """Integers, lists, a C-ordered matrix and a float for a vector port: converted (or
    refused with the port's size) by the Python side, as before the extension."""
    fast = gen.fast("ekf_propagate")
    fn = gen.ekf_propagate
    args = _one(_states(fn, gen, 1, np.random.default_rng(4)), 0, fn)
    expected = fast(*args)
    as_lists = [a.tolist() if isinstance(a, np.ndarray) else a for a in args]
    for got, e in zip(fast(*as_lists), expected):
        assert np.array_equal(got, e)
    c_ordered = [np.ascontiguousarray(a) for a in args]
    for got, e in zip(fast(*c_ordered), expected):
        assert np.array_equal(got, e)
    with pytest.raises(ValueError, match="input 0 has 1 values, expected 4 × 1"):
        fast(1.0, *args[1:])
    with pytest.raises(TypeError, match="takes 7 inputs, got 2"):
        fast(*args[:2])


def test_a_batch_refuses_unequal_or_missing_state_axes(gen):
    fast = gen.fast("psi")
    x, tau = np.zeros((4, 4)), np.zeros((3, 2))
    with pytest.raises(ValueError, match="leading axes differ"):
        fast.batch(x, tau, gen.theta_nominal)
    with pytest.raises(ValueError, match="no input has a leading axis of states"):
        fast.batch(np.zeros(4), np.zeros(2), gen.theta_nominal)
    with pytest.raises(ValueError, match="psi: output 0"):
        fast.batch(x, np.zeros((4, 2)), gen.theta_nominal, out=[np.zeros((4, 3))])


@pytest.mark.parametrize("name", ["psi", "psi_jac", "ekf_propagate"])
def test_a_batch_on_threads_is_the_batch_on_one(gen, name, monkeypatch):
    """``gen.batch`` on 1–3 threads: the same numbers in the same order as one kernel's batch
    (each run of states on its own kernel, written in place into its rows), vector and matrix
    outputs alike; and a refusal of 0 threads."""
    from itogen.runtime.core import threads

    monkeypatch.setattr(threads, "MIN_STATES", 4)        # runs of a few states, not thousands
    fn = getattr(gen, name)
    count = 23
    args = _states(fn, gen, count, np.random.default_rng(20))
    one = gen.fast(name).batch(*args)
    for n_threads in (1, 2, 3):
        spread = gen.batch(name, *args, threads=n_threads)
        assert all(np.array_equal(a, b) for a, b in zip(spread, one)), n_threads
    with pytest.raises(ValueError, match="threads=0"):
        gen.batch(name, *args, threads=0)
