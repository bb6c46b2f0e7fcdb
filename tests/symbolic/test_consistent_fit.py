"""The physically consistent fit (symbolic/identification/consistent_fit.py) solved by IPOPT on
synthetic torques of the double pendulum: a true arm 30 % away from its URDF in log-Cholesky
coordinates and with friction the URDF lacks, torques at random states with N(0, σ²) noise."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from itogen.symbolic.dynamics.models.kinematic_tree import build_tree
from itogen.symbolic.dynamics.models.urdf import read_urdf
from itogen.symbolic.dynamics.regressor import (
    friction_names,
    friction_regressor_function,
    regressor_function,
    standard_names,
    standard_parameters_function,
)
from itogen.symbolic.identification.base_parameters import base_parameters, stacked
from itogen.symbolic.identification.consistency import (
    log_cholesky_of,
)
from itogen.symbolic.identification.consistent_fit import consistent_fit
from tests.helpers import pi_of_theta, robot_urdf

SIGMA = 1e-3                                              # [N·m]
OPTIONS = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
           "ipopt.max_iter": 500}


@pytest.fixture(scope="module")
def pendulum():
    tree = build_tree(read_urdf(robot_urdf("double_pendulum")))
    Y, Yf = regressor_function(tree), friction_regressor_function(tree.n)

    def W_of(seed, count):
        rng = np.random.default_rng(seed)
        q, v, a = (rng.uniform(-1, 1, (count, 2)) * s for s in (np.pi, 2, 5))
        return np.hstack([stacked(Y, q, v, a), stacked(Yf, v)])

    prior = np.array(standard_parameters_function(tree)(tree.layout.nominal)).ravel()
    rng = np.random.default_rng(11)
    truth = np.concatenate([pi_of_theta(log_cholesky_of(b) + rng.normal(0, 0.3, 10))
                            for b in prior.reshape(-1, 10)])
    friction = np.array([0.02, 0.01, 0.005, 0.015, 0.008, -0.004])
    base = base_parameters(W_of(0, 60), standard_names(tree) + friction_names(tree))
    return W_of, prior, np.concatenate([truth, friction]), base


def _solve(W, tau, prior, weight):
    """The fit's standard parameters and friction, and its prior divergence Σ D."""
    fit = consistent_fit(W, tau, prior, np.zeros(6), sigma=SIGMA, weight=weight)
    solver = ca.nlpsol("fit", "ipopt", fit.problem, OPTIONS)
    result = solver(x0=fit.x0, p=fit.parameters)
    assert solver.stats()["success"], solver.stats()["return_status"]
    return np.array(fit.standard(result["x"])).ravel(), float(fit.divergence(result["x"]))


def test_the_fit_finds_the_base_parameters_within_their_sigma_and_stays_real(pendulum):
    """With a light prior (λ = 1e-6) each base parameter is within 4 σ of the truth (σ from
    σ²(W_bᵀW_b)⁻¹), while the URDF's are off by far more; every body is real; on states not
    fitted the torque error is the noise's."""
    W_of, prior, truth, base = pendulum
    W = W_of(1, 300)
    tau = W @ truth + np.random.default_rng(2).normal(0, SIGMA, len(W))
    p, _ = _solve(W, tau, prior, weight=1e-6)
    W_b = W[:, list(base.independent)]
    sigma_b = SIGMA * np.sqrt(np.diag(np.linalg.inv(W_b.T @ W_b)))
    error = np.abs(base.base_of(p) - base.base_of(truth)) / sigma_b
    prior_error = np.abs(base.base_of(np.concatenate([prior, np.zeros(6)]))
                         - base.base_of(truth)) / sigma_b
    assert error.max() < 4, dict(zip(base.names, error.round(1), strict=True))
    assert np.median(prior_error) > 100
    for body in p[:20].reshape(-1, 10):
        log_cholesky_of(body)                              # raises if not a real body
    W_test = W_of(3, 100)
    rms = np.sqrt(np.mean((W_test @ (p - truth)) ** 2))
    assert rms < 0.5 * SIGMA


def test_the_weight_trades_the_data_for_the_prior(pendulum):
    """As λ grows the torque misfit grows and the divergence from the URDF shrinks, and at
    λ = 1e12 (the data weigh nothing beside it) the bodies are the URDF's to 1e-3 of each body's
    mass scale. The prior pulls in J's geometry, not π's: at λ = 100 a body's unseen entries
    may move further from the URDF than at λ = 1e-6, where IPOPT leaves them near its start."""
    W_of, prior, truth, _ = pendulum
    W = W_of(1, 300)
    runs = [_solve(W, W @ truth, prior, weight) for weight in (1e2, 1e6, 1e10)]
    misfits = [np.sqrt(np.mean((W @ (p - truth)) ** 2)) for p, _ in runs]
    divergences = [d for _, d in runs]
    assert misfits == sorted(misfits) and divergences == sorted(divergences, reverse=True)
    p, _ = _solve(W, W @ truth, prior, weight=1e12)
    scale = np.repeat(np.abs(prior.reshape(-1, 10)).max(axis=1), 10)
    assert np.max(np.abs(p[:20] - prior) / scale) < 1e-3


def test_shapes_and_settings_are_checked():
    with pytest.raises(ValueError, match="W must be"):
        consistent_fit(np.ones((5, 3)), np.ones(5), np.ones(10), np.ones(2), sigma=1, weight=0)
    with pytest.raises(ValueError, match="sigma"):
        consistent_fit(np.ones((5, 12)), np.ones(5), np.ones(10), np.ones(2), sigma=0, weight=0)
