"""Sensitivity and robustness of the closed loop (thesis Ch. 5, SPEC §6).

Predicted mean-square error E‖ξ‖² of ξ = [x − x̂; x − x_d] from the generated exact
linearisation, its split X1…X4 (5.23) and gradients, the bounds (5.24–5.28), the printed drift
matrix A_t (5.9) against the exact one, Monte Carlo validation and the worst case over the
Table 4.2 box. The perturbed case is: gains ω0 → (1 + δ_gain) ω0 and the robot's θ = θ₀ + s·hw
(the controller keeps θ₀).
"""

from __future__ import annotations

import copy

import casadi as ca
import numpy as np

from runtime.errors import ItogenError
from runtime.loader import GeneratedModel
from runtime.scenario import Scenario
from runtime.simulate import initial_state

LAWS = ("fixed", "lyapunov")
#: The perturbed case: relative change of ω0 and position in the ± box (1 = upper corner).
GAIN_PERTURBATION = 0.1
THETA_PERTURBATION = 1.0
AFTER = 1.0   # [s] averages are over t ≥ 1 s (the transient excluded)


def _check_law(gen, law):
    if law not in LAWS or f"mse_horizon_{law}" not in gen.function_names:
        raise ItogenError(f"sensitivity is generated for the laws {', '.join(LAWS)} of "
                          f"models with sensitivity=True; not {law!r} on {gen.name}")


def with_gain(scenario: Scenario, scale: float) -> Scenario:
    """The scenario with ω0 multiplied by ``scale`` (the fixed gains scale with it)."""
    sc = copy.deepcopy(scenario)
    sc.data["gain"]["omega0"] *= scale
    return sc


def horizon_inputs(gen: GeneratedModel, scenario: Scenario, law: str):
    """Reference, initial state (Σ0 = 0: x(0) = x̂(0) = x_d(0) exactly) and weights."""
    K = gen.manifest["functions"][f"mse_horizon_{law}"]["inputs"][1]["shape"][1]
    if scenario.n_samples != K:
        raise ItogenError(f"sensitivity needs a {K}-sample scenario (duration "
                          f"{K * scenario.data['dt']:g} s); this one has {scenario.n_samples}")
    t = np.arange(K) * scenario.data["dt"]
    x_d, qddot_d = scenario.reference(t)
    s0 = initial_state(gen, scenario, x_d[:, 0])
    n_sigma = (4 * gen.n) ** 2
    weights = (t >= AFTER).astype(float)
    return np.concatenate([s0, np.zeros(n_sigma)]), x_d, qddot_d, weights / weights.sum(), t


def predict(gen, scenario, law, theta_plant=None) -> dict:
    """Predicted time-averaged E‖ξ‖² (t ≥ 1 s): noise (covariance) and mean parts."""
    state0, x_d, qddot_d, weights, _ = horizon_inputs(gen, scenario, law)
    ctrl = scenario.ctrl_vector(gen.manifest["layouts"]["ctrl"], gen.n)
    theta_plant = gen.theta_nominal if theta_plant is None else theta_plant
    cov, mean, _ = gen.fast(f"mse_horizon_{law}")(state0, x_d, qddot_d, ctrl, theta_plant,
                                                  gen.theta_nominal)
    c, m = float(weights @ np.ravel(cov)), float(weights @ np.ravel(mean))
    return {"mse": c + m, "cov": c, "mean": m}


def gradient(gen, scenario, law, theta_plant) -> dict:
    """d Tr(TΣTᵀ)/d(ω0, ζ0, θ) by the adjoint: ``mse_horizon``'s forward sweep, then the
    generated backward sweep ``mse_adjoint`` over the samples in reverse order."""
    state0, x_d, qddot_d, weights, _ = horizon_inputs(gen, scenario, law)
    ctrl = scenario.ctrl_vector(gen.manifest["layouts"]["ctrl"], gen.n)
    cov, _, states = gen.fast(f"mse_horizon_{law}")(state0, x_d, qddot_d, ctrl, theta_plant,
                                                    gen.theta_nominal)
    entering = np.column_stack([state0, states[:, :-1]])   # the state each sample starts in
    back = slice(None, None, -1)
    ns, n_ctrl = state0.size, ctrl.size
    carry0 = np.zeros(ns + n_ctrl + theta_plant.size)
    carry = gen.fast(f"mse_adjoint_{law}")(carry0, entering[:, back], x_d[:, back],
                                           qddot_d[:, back], weights[back], ctrl, theta_plant,
                                           gen.theta_nominal)[0]
    g_ctrl, g_theta = carry[ns:ns + n_ctrl], carry[ns + n_ctrl:]
    k = _ctrl_index(gen)
    return {"cov": float(weights @ np.ravel(cov)), "omega0": float(g_ctrl[k["omega0"]]),
            "zeta0": float(g_ctrl[k["zeta0"]]), "theta": np.ravel(g_theta)}


def _ctrl_index(gen):
    index, k = {}, 0
    for name, size in gen.manifest["layouts"]["ctrl"]:
        index[name] = k
        k += size
    return index


def gradient_check(gen, scenario, law, theta_plant, *, rel_step=1e-4) -> float:
    """Max relative error of the AD gradient against central differences of the C."""
    if f"mse_adjoint_{law}" not in gen.function_names:
        raise ItogenError(f"no generated gradient for law {law!r}")
    ad = gradient(gen, scenario, law, theta_plant)
    errors = []
    for key, scale in (("omega0", scenario.data["gain"]["omega0"]),
                       ("zeta0", scenario.data["gain"]["zeta0"])):
        h = rel_step * scale
        up, down = copy.deepcopy(scenario), copy.deepcopy(scenario)
        up.data["gain"][key] += h
        down.data["gain"][key] -= h
        fd = (predict(gen, up, law, theta_plant)["cov"]
              - predict(gen, down, law, theta_plant)["cov"]) / (2 * h)
        errors.append(abs(ad[key] - fd) / max(abs(fd), 1e-300))
    g_fd = np.empty_like(ad["theta"])
    for j in range(g_fd.size):
        h = rel_step * max(abs(theta_plant[j]), 1e-3)
        e = np.zeros_like(theta_plant)
        e[j] = h
        g_fd[j] = (predict(gen, scenario, law, theta_plant + e)["cov"]
                   - predict(gen, scenario, law, theta_plant - e)["cov"]) / (2 * h)
    errors.append(float(np.max(np.abs(ad["theta"] - g_fd)) / np.max(np.abs(g_fd))))
    return float(max(errors))


def terms(gen, scenario, law, theta_plant, gain_scale) -> dict:
    """X1…X4 of (5.23) for the perturbed case (first-order X2 by AD)."""
    nominal_gain = predict(gen, scenario, law, theta_plant)
    perturbed = with_gain(scenario, gain_scale)
    total = predict(gen, perturbed, law, theta_plant)
    g = gradient(gen, scenario, law, theta_plant)
    d_omega = (gain_scale - 1) * scenario.data["gain"]["omega0"]
    X1 = nominal_gain["cov"]
    X2 = g["omega0"] * d_omega
    return {"X1": X1, "X2": X2, "X3": total["cov"] - X1 - X2, "X4": total["mean"],
            "total": total["mse"]}


def trajectory_constants(gen, scenario, law, theta_plant, *, every: int = 50) -> dict:
    """Along the noise-free perturbed trajectory: the exact A (continuous equivalent of the
    linearised sample, (Φ_ξ − I)/Δ) against the printed A_t (5.9), and the constants of the
    bounds: α0, d (eigenvector condition), g0 = sup‖G̃_ξ‖, ψ0 = sup‖psi_θ‖."""
    state, x_d, qddot_d, _, t = horizon_inputs(gen, scenario, law)
    ctrl = scenario.ctrl_vector(gen.manifest["layouts"]["ctrl"], gen.n)
    step = gen.fast(f"mse_step_{law}")
    printed = gen.fast("error_dynamics_printed")
    n, n2, dt, r_var = gen.n, 2 * gen.n, scenario.data["dt"], scenario.data["r_var"]
    T = np.block([[np.eye(n2), -np.eye(n2)], [np.eye(n2), np.zeros((n2, n2))]])
    T_inv = np.linalg.inv(T)
    H = np.hstack([np.eye(n), np.zeros((n, n))])
    lay = {name: size for name, size in gen.manifest["layouts"]["loop_state"]}
    rel, alpha, cond, g0, psi0, eig_printed = [], [], [], 0.0, 0.0, []
    for k in range(t.size):
        nxt, _, _, Phi, _ = step(state, x_d[:, k], qddot_d[:, k], ctrl, theta_plant,
                              gen.theta_nominal)
        if k % every == 0 and t[k] >= AFTER:
            A_exact = (T @ Phi @ T_inv - np.eye(2 * n2)) / dt
            ev, V = np.linalg.eig(A_exact)
            alpha.append(-float(np.max(ev.real)))
            cond.append(float(np.linalg.cond(V)))
            x_hat = state[n2:2 * n2]
            P = state[2 * n2:2 * n2 + lay["P"]].reshape(n2, n2, order="F")
            tau = state[2 * n2 + lay["P"] + lay["aux"]:][:n]
            K = _law_gain(gen, scenario, law, state, lay)
            L = P @ H.T @ np.linalg.inv(H @ P @ H.T + r_var * np.eye(n)) / dt
            A_p, G_xi, psi_theta = printed(x_hat, tau, K, L, scenario.data["sigma_w"],
                                           np.sqrt(r_var * dt), gen.theta_nominal)
            rel.append(float(np.linalg.norm(A_p - A_exact) / np.linalg.norm(A_exact)))
            eig_printed.append(float(np.max(np.linalg.eigvals(A_p).real)))
            g0 = max(g0, float(np.linalg.norm(G_xi, 2)))
            psi0 = max(psi0, float(np.linalg.norm(psi_theta, 2)))
        state = nxt
    return {"A_printed_vs_exact_rel": float(np.median(rel)),
            "A_printed_vs_exact_rel_max": float(np.max(rel)),
            "printed_max_real_eig": float(np.max(eig_printed)),
            "alpha0": float(np.min(alpha)), "d": float(np.max(cond)), "g0": g0, "psi0": psi0}


def _law_gain(gen, scenario, law, state, lay):
    """K̃ = [0; Kp Kd] the law applies (fixed: from ω0, ζ0; lyapunov: the loop's K_prev)."""
    n = gen.n
    if law == "fixed":
        w, z = scenario.data["gain"]["omega0"], scenario.data["gain"]["zeta0"]
        K = np.hstack([w**2 * np.eye(n), 2 * z * w * np.eye(n)])
    else:
        K = state[-lay["K_prev"]:].reshape(n, 2 * n, order="F")
    return np.vstack([np.zeros((n, 2 * n)), K])


def bounds(const: dict, *, dA: float, dtheta: float) -> dict:
    """The term-wise bounds (5.24–5.27), their sum, and the printed (5.28)."""
    a, d, g, psi = const["alpha0"], const["d"], const["g0"], const["psi0"]
    if a <= 0:
        return {"terms": [np.inf] * 4, "sum": np.inf, "printed": np.inf}
    t1 = d**2 * g**2 / (2 * a)                              # Eq. (5.24)
    t2 = dA**2 * d**3 * g**2 / a**2                         # Eq. (5.25)
    t3 = dA**2 * g**2 / a**3                                # Eq. (5.26)
    t4 = dtheta**2 * psi**2 * d**2 / a**2                   # Eq. (5.27)
    printed = (d**2 * g / (2 * a) + d**3 * g**2 * dA**2 / a**2 + dA**2 * g**3 / a**2
               + dtheta**2 * psi**2 * d**2 / a**2)          # Eq. (5.28) as printed
    return {"terms": [t1, t2, t3, t4], "sum": t1 + t2 + t3 + t4, "printed": printed}


def seed_mse(seed: int, *, data: dict, source: str, law: str, model, theta_plant) -> dict:
    """One Monte Carlo run (plain-data arguments, so any campaign worker can run it): the
    time-averaged ‖ξ‖² over t ≥ 1 s."""
    from runtime.campaign import worker_model

    gen = worker_model(model)
    scenario = Scenario(data=data, source=source)
    n, lay = gen.n, gen.manifest["layouts"]
    sim = gen.fast(f"closed_loop_sim_{law}")
    chunk, n_sub, K = lay["chunk"], lay["n_sub"], scenario.n_samples
    t = np.arange(K) * scenario.data["dt"]
    x_d, qddot_d = scenario.reference(t)
    ctrl = scenario.ctrl_vector(lay["ctrl"], n)
    rng = np.random.default_rng(seed)
    v, w = rng.standard_normal((n, K)), rng.standard_normal((n * n_sub, K))
    s = initial_state(gen, scenario, x_d[:, 0])
    states = [s[:, None]]
    for c in range(0, K, chunk):
        cols = slice(c, c + chunk)
        s_all, _ = sim(s, x_d[:, cols], qddot_d[:, cols], v[:, cols], w[:, cols], ctrl,
                       np.asarray(theta_plant, float), gen.theta_nominal)
        states.append(s_all)
        s = s_all[:, -1]
    z = np.hstack(states)[: 4 * n, :K]
    xi = np.vstack([z[:2 * n] - z[2 * n:], z[:2 * n] - x_d])
    return {"mse": float(np.mean(np.sum(xi[:, t >= AFTER] ** 2, axis=0)))}


def measured_mse(gen, scenario, law, theta_plant, seeds, *, base_seed=0,
                 campaign: dict | None = None) -> np.ndarray:
    """Time-averaged ‖ξ‖² (t ≥ 1 s) of closed-loop runs, one per seed, run as a campaign
    (``campaign``: the options of :func:`runtime.campaign.run_campaign`)."""
    import json
    from functools import partial

    from runtime.campaign import model_reference, run_campaign

    model = model_reference(gen)
    theta_plant = [float(v) for v in np.asarray(theta_plant, float)]
    task = partial(seed_mse, data=scenario.data, source=scenario.source, law=law, model=model,
                   theta_plant=theta_plant)
    key = json.dumps({"job": "sensitivity", "scenario": scenario.data, "law": law,
                      "model": model, "theta_plant": theta_plant}, sort_keys=True)
    options = {"progress": False, **(campaign or {})}
    results = run_campaign(task, list(range(base_seed, base_seed + seeds)), task_key=key,
                           label=f"sensitivity {scenario.name}", **options)
    return np.array([r["mse"] for r in results])


def worst_case(gen, scenario, law) -> dict:
    """IPOPT: the θ in the ± box maximising the steady-state E‖ξ‖² at rest (the compiled
    ``steady_state_<law>``, derivatives by finite differences of the C)."""
    n, n2 = gen.n, 2 * gen.n
    rest = copy.deepcopy(scenario)
    rest.data["reference"]["amplitude"] = [0.0] * n
    ctrl = rest.ctrl_vector(gen.manifest["layouts"]["ctrl"], n)
    x_d = np.concatenate([np.asarray(rest.data["reference"]["offset"]), np.zeros(n)])
    P_ss, z0 = _steady_observer(gen, rest, law, ctrl, x_d)
    library = gen.library_for(f"steady_state_{law}")
    if library is None:
        raise ItogenError("the worst case needs the compiled steady_state function")
    f = ca.external(f"steady_state_{law}", str(library),
                    {"enable_fd": True, "fd_method": "central"})
    x = ca.MX.sym("x", gen.theta_nominal.size + 2 * n2)
    p = ca.MX.sym("p", P_ss.size + x_d.size + ctrl.size + gen.theta_nominal.size)
    mse, g = f(x, p)
    solver = ca.nlpsol("worst_case", "ipopt", {"x": x, "p": p, "f": -mse, "g": g},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                        "ipopt.hessian_approximation": "limited-memory", "ipopt.tol": 1e-9,
                        "ipopt.bound_relax_factor": 0.0})
    hw, th0 = gen.theta_halfwidth, gen.theta_nominal
    free = np.full(2 * n2, np.inf)
    params = np.concatenate([P_ss, x_d, ctrl, th0])
    sol = solver(x0=np.concatenate([th0, z0]), p=params,
                 lbx=np.concatenate([th0 - hw, -free]), ubx=np.concatenate([th0 + hw, free]),
                 lbg=0, ubg=0)
    nominal = -float(solver(x0=np.concatenate([th0, z0]), p=params,
                            lbx=np.concatenate([th0, -free]), ubx=np.concatenate([th0, free]),
                            lbg=0, ubg=0)["f"])
    theta = np.array(sol["x"]).ravel()[: th0.size]
    return {"theta": theta, "mse_predicted": -float(sol["f"]), "mse_nominal": nominal,
            "status": solver.stats()["return_status"], "scenario": rest,
            "box_position": (theta - th0) / np.where(hw > 0, hw, 1)}


def _steady_observer(gen, scenario, law, ctrl, x_d):
    """Run the noise-free loop at rest for 2 s: the observer covariance P and state settle."""
    lay = gen.manifest["layouts"]
    sim = gen.fast(f"closed_loop_sim_{law}")
    chunk, n = lay["chunk"], gen.n
    s = initial_state(gen, scenario, x_d)
    zeros = [np.zeros((size, chunk)) for size in (2 * n, n, n, n * lay["n_sub"])]
    for _ in range(2):
        s_all, _ = sim(s, np.tile(x_d[:, None], chunk), *zeros[1:], ctrl, gen.theta_nominal,
                       gen.theta_nominal)
        s = s_all[:, -1]
    n2 = 2 * n
    return s[2 * n2:2 * n2 + n2 * n2], s[:2 * n2]
