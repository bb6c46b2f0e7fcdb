"""The chunked compiled evaluation that carries the estimators (``chunked_call``,
``FastFunction``) against the per-sample Functions mapped by CasADi."""

from __future__ import annotations

import numpy as np
import pytest

from itogen.runtime.core.fastcall import FastFunction, VMFunction, chunked_call
from itogen.runtime.core.records import simulate_record
from itogen.runtime.estimation.estimate import _regression_columns
from tests.estimation.conftest import ch6, truth_kappa

# -- chunked compiled evaluation ------------------------------------------------------------------


@pytest.fixture(scope="module")
def long_record(gen):
    """A record whose N − 2 = 11 234 regression samples are one chunk and a remainder."""
    return simulate_record(gen, ch6(), samples=11_236, seed=7)


@pytest.mark.parametrize("length", [11_234, 777], ids=["chunk_and_remainder", "short"])
def test_chunked_sum_equals_casadi_map(gen, ref, long_record, length):
    cols = {k: c[:, :length] for k, c in _regression_columns(long_record).items()}
    shared = {"dt": long_record.dt, "theta": gen.theta_nominal}
    got = chunked_call(gen, "normal_equations", cols, shared, reduce=True)
    fn = ref["normal_equations"]
    summed = fn.map("reference_sum", "serial", length, [7, 8], [0, 1, 2])
    expected = summed(**cols, **shared)
    for name in ("J0", "b0", "c0"):
        g, e = got[name], np.array(expected[name]).reshape(np.shape(got[name]))
        # A sum of 10⁴ terms of one sign (J0's diagonal, c0) in a different order.
        assert np.max(np.abs(g - e)) <= 1e-12 * np.max(np.abs(e)), name


@pytest.mark.parametrize("length", [11_234, 777], ids=["chunk_and_padding", "short"])
def test_chunked_concatenate_equals_casadi_map(gen, ref, long_record, length):
    cols = {k: c[:, :length] for k, c in _regression_columns(long_record).items()}
    kappa = truth_kappa(long_record)
    shared = {"kappa": kappa, "dt": long_record.dt, "theta": gen.theta_nominal}
    got = chunked_call(gen, "whitened_residual", cols, shared, reduce=False)["r"]
    expected = np.array(ref["whitened_residual"].map(length)(**cols, **shared)["r"])
    assert got.shape == expected.shape == (gen.n, length)
    assert np.max(np.abs(got - expected)) <= 1e-12 * np.max(np.abs(expected))


# -- FastFunction (ctypes on the generated C) -----------------------------------------------------


def _random_input(rng, shape, name, gen):
    if name == "dt":
        return float(rng.uniform(1e-3, 1e-2))
    if name == "sigma_e":
        return float(rng.uniform(1e-5, 1e-3))
    if name == "theta":
        return gen.theta_nominal
    return rng.uniform(-0.8, 0.8, shape)


def _slave_sim_inputs(gen, record, rng):
    """A chunk of a real record: random inputs would drive the 10⁴-step mapaccum to overflow."""
    chunk = gen.slave_sim.size2_in(1)
    qm, tau = record.qm, record.tau
    return [np.concatenate([record.qs[:, 0], record.qs[:, 1]]), qm[:, :chunk], qm[:, 1:chunk + 1],
            tau[:, 2:chunk + 2], rng.standard_normal((gen.n, chunk)), record.truth["Kp"],
            record.truth["Kd"], record.dt, 3e-4, gen.theta_nominal]


FAST_CASES = ["psi_jac", "slave_error_model", "regression_terms", "master_torque_map",
              "normal_equations_sum", "whitened_residual_map", "slave_sim", "M", "N"]


@pytest.mark.parametrize("name", FAST_CASES)
def test_fast_function_equals_casadi(gen, ref, long_record, name):
    """FastFunction (numpy buffers straight into the C) and VMFunction equal the in-memory
    Function at random inputs to 1e-12: sparse outputs (psi_jac, A and G, Y), broadcast inputs
    (dt, θ, κ of the chunk functions), the mapaccum of ``slave_sim``."""
    if not gen.compiled:
        pytest.skip("no C compiler: FastFunction needs the compiled library")
    fn = ref[name]
    rng = np.random.default_rng(70 + FAST_CASES.index(name))
    if name == "slave_sim":
        args = _slave_sim_inputs(gen, long_record, rng)
    else:
        args = [_random_input(rng, fn.sparsity_in(i).shape, fn.name_in(i), gen)
                for i in range(fn.n_in())]
    expected = [np.array(v) for v in fn.call([np.asarray(a, float) for a in args])]
    fn_c = getattr(gen, name)             # compiles a lazily compiled group on first use
    fast = FastFunction(gen.library_for(name), fn_c)
    assert isinstance(gen.fast(name), FastFunction)
    for impl in (fast, VMFunction(fn)):
        got = impl(*args)
        assert len(got) == len(expected)
        for g, e in zip(got, expected):
            e = e.ravel() if e.shape[1] == 1 else e
            assert g.shape == e.shape
            assert np.max(np.abs(g - e), initial=0) <= 1e-12 * max(np.max(np.abs(e)), 1e-300)
    if name == "psi_jac":   # the structural zeros come back as zeros
        sp = fn.sparsity_out(0)
        assert sp.nnz() < sp.numel()
        assert np.all(fast(*args)[0][~_dense_mask(sp)] == 0)


def _dense_mask(sp):
    rows, cols = sp.get_triplet()
    mask = np.zeros(sp.shape, dtype=bool)
    mask[rows, cols] = True
    return mask


def test_fast_function_checks_its_inputs(gen):
    if not gen.compiled:
        pytest.skip("no C compiler: FastFunction needs the compiled library")
    fast = gen.fast("M")
    with pytest.raises(TypeError, match="takes 2 inputs"):
        fast(np.zeros(2))
    with pytest.raises(ValueError, match="has 3 values"):
        fast(np.zeros(3), gen.theta_nominal)


@pytest.mark.parametrize("impl", ["compiled", "vm"])
def test_fast_function_by_port_name_as_casadi_does(gen, impl):
    """Inputs by name give the outputs by name, the same numbers as by position; a missing,
    an unknown or a mixed call is refused naming the ports."""
    if impl == "compiled" and not gen.compiled:
        pytest.skip("no C compiler: FastFunction needs the compiled library")
    fn = gen.fast("psi") if impl == "compiled" else VMFunction(gen.psi)
    x, tau = np.array([0.1, -0.2, 0.3, 0.4]), np.array([0.01, -0.02])
    by_name = fn(tau=tau, theta=gen.theta_nominal, x=x)
    assert list(by_name) == ["psi"]
    assert np.array_equal(by_name["psi"], fn(x, tau, gen.theta_nominal)[0])
    with pytest.raises(TypeError, match="takes x, tau, theta; missing: theta"):
        fn(x=x, tau=tau)
    with pytest.raises(TypeError, match="unknown: q"):
        fn(x=x, tau=tau, theta=gen.theta_nominal, q=x)
    with pytest.raises(TypeError, match="by position or by name, not both"):
        fn(x, tau=tau, theta=gen.theta_nominal)
