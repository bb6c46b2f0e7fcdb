"""The energy-constrained gain laws, thesis and lyapunov, and their NLP (eqs. 3.24–3.30).

The closed form (3.30) is checked against its own problem: the constraints hold, no feasible
gain does better, the multiplier (3.29) satisfies stationarity, IPOPT finds the same optimum.
The guard keeps the previous gain, never NaN. S solves the Lyapunov equation (scipy).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.linalg
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from itogen.symbolic.codegen.workspace import Workspace
from itogen.symbolic.control.energy_gain import (
    EPS_GAIN,
    energy_gain,
    gain_lyapunov,
    gain_nlp,
    gain_thesis,
    lyapunov_S,
)
from itogen.symbolic.dynamics.models import phantom_omni
from tests.helpers import assert_close

#: Rounding tolerance for sums of a few dozen products, relative to their size.
ROUNDING = 1e-12
#: test-a.toml: ω0, ζ0, and E = "matched" = n(ω0⁴ + 4ζ0²ω0²) for n = 2.
OMEGA0, ZETA0 = 20.0, 0.7
E_MATCHED = 2 * (OMEGA0**4 + 4 * ZETA0**2 * OMEGA0**2)
LAWS = {"thesis": gain_thesis, "lyapunov": gain_lyapunov}


def selector(n):
    """Π = diag(0_n, I_n), written out independently of the code under test."""
    return np.diag(np.r_[np.zeros(n), np.ones(n)])


@st.composite
def problems(draw, n=2):
    """(f, W, E, Q_t): f of scale 10^[-6, 0], any W, E in 10^[0, 6], Q_t SPD."""
    n2 = 2 * n
    unit = st.floats(-1, 1)
    f = draw(arrays(np.float64, n2, elements=unit))
    f = f * 10.0 ** draw(st.floats(-6, 0)) + 1e-6 * np.eye(n2)[0]   # |f| ≥ ~1e-6 > guard
    W = draw(arrays(np.float64, (n2, n2), elements=st.floats(-100, 100)))
    # Away from the guard (Π W f = 0 is the guard's case, tested below): ‖Π W f‖ not tiny.
    PiWf = np.linalg.norm(W[n:] @ f)
    assume(PiWf > 1e-3 * np.abs(W).max() * np.linalg.norm(f) and PiWf**2 > 1e6 * EPS_GAIN)
    B = draw(arrays(np.float64, (n2, n2), elements=unit))
    Q = B @ B.T + draw(st.floats(1e-2, 10)) * np.eye(n2)
    E = 10.0 ** draw(st.floats(0, 6))
    return f, W, E, Q


def closed_form(law, f, W, E, Q):
    K, lam = LAWS[law](len(f) // 2)(f, W, E, Q)
    return np.array(K), float(lam)


def objective(W, f, K):
    """Tr(W f fᵀ K̃ᵀ), the quantity (3.24) maximises."""
    return float(np.trace(W @ np.outer(f, f) @ K.T))


def energy(K, Q):
    return float(np.trace(K @ Q @ K.T))


def random_feasible(rng, n, E, Q, count):
    """``count`` gains with zero upper rows and Tr(K̃ Q K̃ᵀ) = E exactly (up to rounding)."""
    out = np.zeros((count, 2 * n, 2 * n))
    out[:, n:, :] = rng.standard_normal((count, n, 2 * n))
    scale = np.sqrt(E / np.einsum("kij,jl,kil->k", out, Q, out))
    return out * scale[:, None, None]


@pytest.mark.parametrize("law", LAWS)
@settings(max_examples=80)
@given(problem=problems())
def test_gain_meets_its_constraints(law, problem):
    f, W, E, Q = problem
    K, _ = closed_form(law, f, W, E, Q)
    assert np.all(np.isfinite(K))
    assert np.array_equal(K[:2], np.zeros((2, 4))), "T K̃ ≠ 0: upper rows must be zero"
    assert abs(energy(K, Q) - E) <= 1e-10 * E, f"Tr(K̃QK̃ᵀ) = {energy(K, Q)} ≠ E = {E}"


@pytest.mark.parametrize("law", LAWS)
@settings(max_examples=30)
@given(problem=problems(), seed=st.integers(0, 2**32 - 1))
def test_gain_maximises_the_objective_over_feasible_gains(law, problem, seed):
    f, W, E, Q = problem
    K, _ = closed_form(law, f, W, E, Q)
    best = objective(W, f, K)
    assert best > 0
    rng = np.random.default_rng(seed)
    others = random_feasible(rng, 2, E, Q, 2000)
    # ... and feasible gains near the optimum: K̃ + small steps, pulled back onto the sphere.
    steps = K[None] + 1e-3 * np.sqrt(E) * random_feasible(rng, 2, 1.0, Q, 500)
    steps *= np.sqrt(E / np.einsum("kij,jl,kil->k", steps, Q, steps))[:, None, None]
    candidates = np.concatenate([others, steps])
    values = np.einsum("ij,kij->k", W @ np.outer(f, f), candidates)
    assert values.max() <= best * (1 + ROUNDING), (values.max(), best)


@pytest.mark.parametrize("law", LAWS)
@settings(max_examples=80)
@given(problem=problems())
def test_multiplier_satisfies_stationarity(law, problem):
    """∂/∂K̃ of the Lagrangian (3.26), acceleration rows: Π W f fᵀ = 2 λ K̃ Q_t (eq. 3.27)."""
    f, W, E, Q = problem
    K, lam = closed_form(law, f, W, E, Q)
    lhs = selector(2) @ W @ np.outer(f, f)
    assert lam > 0
    assert_close(2 * lam * K @ Q, lhs, 1e-10, np.abs(lhs).max(), "2λK̃Q vs ΠWffᵀ")


@pytest.mark.parametrize("law", LAWS)
def test_gain_equals_3_30_written_out(law):
    """One problem by a direct numpy transcription of (3.30) and (3.29)."""
    rng = np.random.default_rng(7)
    f, W = rng.standard_normal(4), rng.standard_normal((4, 4))
    B = rng.standard_normal((4, 4))
    Q, E = B @ B.T + np.eye(4), 1e3
    Pi, Qinv_f = selector(2), np.linalg.solve(Q, f)
    a, b = f @ Qinv_f, f @ W.T @ Pi @ W @ f
    K_ref = np.sqrt(E) * Pi @ W @ np.outer(f, Qinv_f) / np.sqrt(a * b)
    K, lam = closed_form(law, f, W, E, Q)
    assert_close(K, K_ref, ROUNDING, np.abs(K_ref).max(), "K̃")
    assert_close(lam, np.sqrt(a * b) / (2 * np.sqrt(E)), ROUNDING, lam, "λ")


# -- the guard ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def guarded_gain() -> ca.Function:
    """``energy_gain`` with every input symbolic, as the control step uses it."""
    W, f, E = ca.SX.sym("W", 4, 4), ca.SX.sym("f", 4), ca.SX.sym("E")
    Q, K_prev, eps = ca.SX.sym("Q_t", 4, 4), ca.SX.sym("K_prev", 4, 4), ca.SX.sym("eps_gain")
    K, guarded = energy_gain(W, f, E, Q, K_prev, eps)
    return ca.Function("guarded_gain", [W, f, E, Q, K_prev, eps],
                       [K, guarded, ca.jacobian(K, f)],
                       ["W", "f", "E", "Q_t", "K_prev", "eps_gain"],
                       ["K_tilde", "guarded", "K_tilde_jac_f"])


W_GENERIC = np.arange(16.0).reshape(4, 4) / 10 + np.eye(4)


@pytest.mark.parametrize(("f", "W"), [
    (np.zeros(4), W_GENERIC),                                    # f = 0
    (np.array([1e-10, 0, 0, 0]), W_GENERIC),                     # fᵀQ⁻¹f = 1e-20 < eps
    (np.array([1e-3, 2e-3, -1e-3, 0]), np.diag([1.0, 1, 0, 0])),  # Π W f = 0, f ≠ 0
], ids=["zero", "tiny", "Pi_W_f_zero"])
def test_guard_keeps_previous_gain_without_nan(guarded_gain, f, W):
    K_prev = np.vstack([np.zeros((2, 4)), np.arange(8.0).reshape(2, 4)])
    K, guarded, jac = (np.array(v) for v in guarded_gain(W, f, 1e4, np.eye(4), K_prev,
                                                         EPS_GAIN))
    assert guarded.item() == 1
    assert np.array_equal(K, K_prev)
    assert np.all(np.isfinite(jac)), "the derivative through the guard must not be NaN"


def test_guard_passes_just_above_threshold(guarded_gain):
    f = np.array([2e-9, 0, 0, 0])                   # fᵀf = 4e-18 ≥ eps; ‖ΠWf‖² ≫ eps
    W = np.eye(4) + np.eye(4, k=-2) * 1e3
    K, guarded, _ = (np.array(v) for v in guarded_gain(W, f, 1e4, np.eye(4), np.zeros((4, 4)),
                                                       EPS_GAIN))
    assert guarded.item() == 0
    assert abs(np.trace(K @ K.T) - 1e4) <= 1e-10 * 1e4


@pytest.mark.parametrize("law", LAWS)
def test_gain_functions_at_zero_error_give_zero_not_nan(law):
    K, lam = closed_form(law, np.zeros(4), W_GENERIC, 1e4, np.eye(4))
    assert np.array_equal(K, np.zeros((4, 4))) and lam == 0.0


# -- the Lyapunov weight -----------------------------------------------------------------------


def nominal_A0(n, omega0, zeta0):
    I, Z = np.eye(n), np.zeros((n, n))
    return np.block([[Z, I], [-omega0**2 * I, -2 * zeta0 * omega0 * I]])


@pytest.mark.parametrize("n", [1, 2, 3])
@settings(max_examples=40)
@given(omega0=st.floats(0.5, 200), zeta0=st.floats(0.05, 3))
def test_lyapunov_S_solves_the_lyapunov_equation(n, omega0, zeta0):
    S = np.array(ca.evalf(lyapunov_S(n, omega0, zeta0)))
    A0 = nominal_A0(n, omega0, zeta0)
    reference = scipy.linalg.solve_continuous_lyapunov(A0.T, -np.eye(2 * n))
    scale = np.abs(reference).max()
    assert_close(S, reference, 1e-10, scale, "S vs scipy")
    residual = A0.T @ S + S @ A0 + np.eye(2 * n)
    assert_close(residual, np.zeros_like(S), ROUNDING, np.abs(A0).max() * scale, "residual")
    assert np.array_equal(S, S.T)
    assert np.linalg.eigvalsh(S).min() > 0


# -- IPOPT on (3.26) ---------------------------------------------------------------------------


def feasible_start(rng, n, E, Q, W, f):
    """A random feasible K̃ with a positive objective (flip it if needed)."""
    K = random_feasible(rng, n, E, Q, 1)[0]
    return K if objective(W, f, K) > 0 else -K


@pytest.mark.parametrize("convex", [False, True], ids=["equality", "convex"])
@pytest.mark.parametrize("law", LAWS)
def test_nlp_agrees_with_closed_form(law, convex):
    n, rng = 2, np.random.default_rng(11)
    model = phantom_omni()
    if law == "thesis":
        x, tau = np.array([0.2, -0.4, 0.5, -1.0]), np.array([0.05, -0.02])
        W = np.array(Workspace(model).function("psi_jac")(x, tau, model.param_nominal))
    else:
        W = np.array(ca.evalf(lyapunov_S(n, OMEGA0, ZETA0)))
    f = np.array([3e-3, -2e-3, 4e-2, 1e-2])
    B = rng.standard_normal((4, 4))
    Q = B @ B.T + 4 * np.eye(4)
    K_an, lam = closed_form(law, f, W, E_MATCHED, Q)
    solver = gain_nlp(n, convex=convex)
    p = np.concatenate([f, W.ravel(order="F"), [E_MATCHED], Q.ravel(order="F")])
    zeros = np.zeros(2 * n * n)
    sol = solver(x0=feasible_start(rng, n, E_MATCHED, Q, W, f).ravel(order="F"), p=p,
                 lbg=np.r_[zeros, -np.inf if convex else E_MATCHED], ubg=np.r_[zeros, E_MATCHED])
    assert solver.stats()["success"], solver.stats()["return_status"]
    K = np.array(sol["x"]).reshape(4, 4, order="F")
    assert np.linalg.norm(K - K_an) <= 1e-6 * np.linalg.norm(K_an)
    # CasADi's convention ∇f + ∇gᵀ λ_g = 0 with f = −Tr(W f fᵀ K̃ᵀ) makes λ_g = +λ (3.29).
    lam_ipopt = float(sol["lam_g"][-1])
    assert abs(lam_ipopt - lam) <= 1e-6 * lam, (lam_ipopt, lam)
