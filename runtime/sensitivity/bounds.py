"""The bounds (5.24–5.28) of Chapter 5 and the assumptions behind them, measured.

The thesis bounds the terms of (5.23) from α0 (−α0 the largest real part of the eigenvalues of
A_t), g0 = sup‖G̃_ξ‖, ψ0 = sup‖psi_θ‖ and d, "the size of the matrix A_t", under the assumption
‖Φ(t,τ)‖ ≤ e^{−α0(t−τ)}. That assumption does not hold for a non-normal A (for a constant
diagonalisable A = VΛV⁻¹ only ‖e^{As}‖ ≤ κ(V) e^{−α0 s} does), so the bounds are evaluated
twice: with d as printed (the matrix size) and with d = κ(V), the substitution that repairs
the assumption; both are compared with the predicted E‖ξ‖².
"""

from __future__ import annotations

import numpy as np

from itogen.runtime.core.memo import Memo
from itogen.runtime.core.scenario import joint_matrix
from itogen.runtime.sensitivity.analysis import AFTER, horizon_inputs, predict, with_gain


def trajectory_constants(gen, scenario, law, theta_plant, *, every: int = 50) -> dict:
    """Along the noise-free perturbed trajectory: the exact A (continuous equivalent of the
    linearised sample, (Φ_ξ − I)/Δ) against the printed A_t (5.9), the constants of the bounds
    (α0, κ(V), g0 = sup‖G̃_ξ‖, ψ0 = sup‖psi_θ‖, the matrix size m) and the samples' Φ_ξ."""
    state, x_d, qddot_d, _, t = horizon_inputs(gen, scenario, law)
    ctrl = scenario.ctrl_vector(gen.manifest["layouts"]["ctrl"], gen.n)
    step = gen.fast(f"mse_step_{law}")
    printed = gen.fast("error_dynamics_printed")
    n, n2, dt, r_var = gen.n, 2 * gen.n, scenario.data["dt"], scenario.data["r_var"]
    sigma_w = joint_matrix(scenario.data["sigma_w"], n)
    T = np.block([[np.eye(n2), -np.eye(n2)], [np.eye(n2), np.zeros((n2, n2))]])
    T_inv = np.linalg.inv(T)
    H = np.hstack([np.eye(n), np.zeros((n, n))])
    lay = {name: size for name, size in gen.manifest["layouts"]["loop_state"]}
    rel, alpha, cond, g0, psi0, eig_printed, a_norm, f_norm = [], [], [], 0.0, 0.0, [], [], []
    phi_xi = []
    for k in range(t.size):
        out = step(state=state, x_d=x_d[:, k], qddot_d=qddot_d[:, k], ctrl=ctrl,
                   theta_plant=theta_plant, theta=gen.theta_nominal)
        nxt, Phi = out["state_next"], out["Phi"]
        if t[k] >= AFTER:
            phi_xi.append(T @ Phi @ T_inv)
        if k % every == 0 and t[k] >= AFTER:
            A_exact = (phi_xi[-1] - np.eye(2 * n2)) / dt
            ev, V = np.linalg.eig(A_exact)
            alpha.append(-float(np.max(ev.real)))
            cond.append(float(np.linalg.cond(V)))
            a_norm.append(float(np.linalg.norm(A_exact, 2)))
            x_hat = state[n2:2 * n2]
            f_norm.append(float(np.linalg.norm(x_d[:, k] - x_hat)))
            P = state[2 * n2:2 * n2 + lay["P"]].reshape(n2, n2, order="F")
            tau = state[2 * n2 + lay["P"] + lay["aux"]:][:n]
            K = _law_gain(gen, scenario, law, state, lay)
            L = P @ H.T @ np.linalg.inv(H @ P @ H.T + r_var * np.eye(n)) / dt
            ed = printed(x_hat=x_hat, tau=tau, K_tilde=K, L=L, sigma_w=sigma_w,
                         sigma_a=scenario.data["sigma_a"],
                         sigma_v=np.sqrt(r_var * dt), theta=gen.theta_nominal)
            A_p, G_xi, psi_theta = ed["A"], ed["G_xi"], ed["psi_theta"]
            rel.append(float(np.linalg.norm(A_p - A_exact) / np.linalg.norm(A_exact)))
            eig_printed.append(float(np.max(np.linalg.eigvals(A_p).real)))
            g0 = max(g0, float(np.linalg.norm(G_xi, 2)))
            psi0 = max(psi0, float(np.linalg.norm(psi_theta, 2)))
        state = nxt
    return {"A_printed_vs_exact_rel": float(np.median(rel)),
            "A_printed_vs_exact_rel_max": float(np.max(rel)),
            "printed_max_real_eig": float(np.max(eig_printed)),
            "alpha0": float(np.min(alpha)), "d": float(np.max(cond)), "g0": g0, "psi0": psi0,
            "m": 4 * n, "A_exact_norm_max": float(np.max(a_norm)),
            "f_norm_median": float(np.median(f_norm)), "dt": dt, "phi_xi": np.array(phi_xi)}


def _law_gain(gen, scenario, law, state, lay):
    """K̃ = [0; Kp Kd] the law applies (fixed: from ω0, ζ0; lyapunov: the loop's K_prev)."""
    n = gen.n
    if law == "fixed":
        w, z = scenario.data["gain"]["omega0"], scenario.data["gain"]["zeta0"]
        K = np.hstack([w**2 * np.eye(n), 2 * z * w * np.eye(n)])
    else:
        K = state[-lay["K_prev"]:].reshape(n, 2 * n, order="F")
    return np.vstack([np.zeros((n, 2 * n)), K])


def phi_norm_ratio(phi_steps, dt: float, alpha0: float, *, start_every: int = 500,
                   window: float = 3.0) -> dict:
    """Worst sup ‖Φ(t,τ)‖₂ · e^{α0(t−τ)} over start samples τ (every ``start_every``) and lags
    up to ``window`` [s], Φ(t,τ) the product of the one-sample transitions ``phi_steps``.
    The thesis's assumption under (5.24) is that this ratio is ≤ 1."""
    m, lags = phi_steps.shape[1], int(round(window / dt))
    worst, at = 0.0, 0.0
    for i in range(0, max(phi_steps.shape[0] - lags, 1), start_every):
        Phi, products = np.eye(m), []
        for step in phi_steps[i:i + lags]:
            Phi = step @ Phi
            products.append(Phi)
        lag = dt * np.arange(1, len(products) + 1)
        r = np.linalg.norm(np.array(products), 2, axis=(1, 2)) * np.exp(alpha0 * lag)
        j = int(np.argmax(r))
        if r[j] > worst:
            worst, at = float(r[j]), float(lag[j])
    return {"worst_ratio": worst, "at_lag_s": at}


def bounds(const: dict, *, dA: float, dtheta: float, d: float) -> dict:
    """The term-wise bounds (5.24–5.27), their sum, and (5.28) as printed, for a given d."""
    a, g, psi = const["alpha0"], const["g0"], const["psi0"]
    if a <= 0:
        raise ValueError(f"the bounds need α0 > 0 (stable A); α0 = {a:g}")
    t1 = d**2 * g**2 / (2 * a)                              # Eq. (5.24)
    t2 = dA**2 * d**3 * g**2 / a**2                         # Eq. (5.25)
    t3 = dA**2 * g**2 / a**3                                # Eq. (5.26)
    t4 = dtheta**2 * psi**2 * d**2 / a**2                   # Eq. (5.27)
    printed = (d**2 * g / (2 * a) + d**3 * g**2 * dA**2 / a**2 + dA**2 * g**3 / a**2
               + dtheta**2 * psi**2 * d**2 / a**2)          # Eq. (5.28) as printed
    return {"d": float(d), "terms": [t1, t2, t3, t4], "sum": t1 + t2 + t3 + t4,
            "printed": printed}


def case_bounds(const: dict, *, dA: float, dtheta: float) -> dict:
    """Both readings of d: ``printed_d`` (matrix size m) and ``corrected_d`` (κ(V))."""
    return {"printed_d": bounds(const, dA=dA, dtheta=dtheta, d=const["m"]),
            "corrected_d": bounds(const, dA=dA, dtheta=dtheta, d=const["d"])}


def gain_delta_A(scenario, scale: float) -> float:
    """‖δA‖₂ of ω0 → scale · ω0: δA = [[0, δK̃], [0, −δK̃]] (5.11), so ‖δA‖₂ = √2 ‖δK̃‖₂
    (5.29 with equality), δK̃ = [0; δKp δKd] with δKp, δKd multiples of I."""
    w0, z0 = scenario.data["gain"]["omega0"], scenario.data["gain"]["zeta0"]
    return float(np.sqrt(2) * np.hypot((scale**2 - 1) * w0**2, 2 * z0 * (scale - 1) * w0))


def x2_linearity(gen, scenario, law, theta_plant, slope: float, const: dict,
                 *, scales=(1.1, 1.01), memo: Memo | None = None) -> dict:
    """X2 is first order in δA, the thesis bounds it by a term in ‖δA‖² (5.25): at two gain
    changes, the first-order X2 = slope · δω0 and the measured change of the noise part of the
    prediction, X2 + X3, against ‖δA‖; and the ‖δA‖ below which (5.25) is < |X2|."""
    X1 = predict(gen, scenario, law, theta_plant, memo=memo)["cov"]
    w0 = scenario.data["gain"]["omega0"]
    dA = [gain_delta_A(scenario, s) for s in scales]
    X2 = [slope * (s - 1) * w0 for s in scales]
    change = [predict(gen, with_gain(scenario, s), law, theta_plant, memo=memo)["cov"] - X1
              for s in scales]
    a, g = const["alpha0"], const["g0"]
    per_dA = abs(X2[0]) / dA[0]                      # |X2| = per_dA · ‖δA‖ to first order
    fails_below = {name: per_dA * a**2 / (d**3 * g**2)                          # Eq. (5.25)
                   for name, d in (("printed_d", const["m"]), ("corrected_d", const["d"]))}
    return {"gain_scales": list(scales), "dA": dA, "X2_first_order": X2,
            "cov_change_X2_plus_X3": change, "ratio_dA": dA[0] / dA[1],
            "ratio_dA_squared": (dA[0] / dA[1]) ** 2, "ratio_X2": X2[0] / X2[1],
            "ratio_cov_change": change[0] / change[1], "bound_5_25_below_X2_for_dA_below":
            fails_below}
