"""The worst θ in the ± box (thesis §5.5): the θ that maximises the steady-state E‖ξ‖² of the
loop at rest, by IPOPT on the generated ``steady_state`` (the Phantom), or by L-BFGS-B on the
same quantity solved at runtime from mse_step's Φ and Γ (a URDF arm)."""

from __future__ import annotations

import copy

import casadi as ca
import numpy as np

from itogen.runtime.control.simulate import initial_state
from itogen.runtime.core.errors import ItogenError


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
    f = ca.external(gen.symbol(f"steady_state_{law}"), str(library),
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


def steady_mse(gen, law, theta_plant, *, state_rest, x_d, ctrl, P, iterations: int = 30
               ) -> tuple[float, np.ndarray]:
    """The steady-state E‖ξ‖² at a reference at rest for the robot's θ, from mse_step (the
    runtime form of the generated ``steady_state``): the equilibrium z* = F(z*) of z = [x; x̂]
    with P held, by Newton's method on F(z) − z with mse_step's Φ, then Σ = ΦΣΦᵀ + ΓΓᵀ by
    scipy's discrete Lyapunov solver and E‖ξ‖² = Tr(TΣTᵀ) + ‖ξ(z*)‖². Returns it and z*."""
    from scipy.linalg import solve_discrete_lyapunov

    n = gen.n
    m, lay = 4 * n, dict(gen.manifest["layouts"]["loop_state"])
    step = gen.fast(f"mse_step_{law}")
    state = state_rest.copy()
    for _ in range(iterations):
        state[m:m + lay["P"]] = P
        out = step(state=np.concatenate([state, np.zeros(m * m)]), x_d=x_d, qddot_d=np.zeros(n),
                   ctrl=ctrl, theta_plant=theta_plant, theta=gen.theta_nominal)
        F, Phi, Gamma = np.ravel(out["state_next"])[:state.size], out["Phi"], out["Gamma"]
        residual = F[:m] - state[:m]
        if np.max(np.abs(residual)) < 1e-13:
            break
        z = state[:m] - np.linalg.solve(np.asarray(Phi) - np.eye(m), residual)
        state = F.copy()
        state[:m] = z
    Sigma = solve_discrete_lyapunov(np.asarray(Phi), np.asarray(Gamma) @ np.asarray(Gamma).T)
    T = np.block([[np.eye(2 * n), -np.eye(2 * n)], [np.eye(2 * n), np.zeros((2 * n, 2 * n))]])
    xi = T @ state[:m] - np.concatenate([np.zeros(2 * n), x_d])
    return float(np.trace(T @ Sigma @ T.T) + xi @ xi), state[:m]


def worst_case_runtime(gen, scenario, law) -> dict:
    """The θ in the ± box maximising :func:`steady_mse`, by L-BFGS-B over the box's
    coordinates u ∈ [−1, 1] (θ = θ₀ + u·hw) with finite-difference gradients: for a model
    whose ``steady_state`` is not generated (a URDF arm's 28 × 28 Σ makes its solve 784 × 784)."""
    from scipy.optimize import minimize

    n = gen.n
    rest = copy.deepcopy(scenario)
    rest.data["reference"]["amplitude"] = [0.0] * n
    ctrl = rest.ctrl_vector(gen.manifest["layouts"]["ctrl"], n)
    x_d = np.concatenate([np.asarray(rest.data["reference"]["offset"]), np.zeros(n)])
    state_rest = _settled_state(gen, rest, law, ctrl, x_d)
    n2 = 2 * n
    P_ss = state_rest[2 * n2:2 * n2 + n2 * n2]            # as _steady_observer's, one run
    hw, th0 = gen.theta_halfwidth, gen.theta_nominal
    free = np.flatnonzero(hw > 0)

    def theta_of(u):
        theta = th0.copy()
        theta[free] += u * hw[free]
        return theta

    start = state_rest.copy()     # Newton from the last equilibrium: 1–3 steps, not ~10

    def objective(u):
        value, z = steady_mse(gen, law, theta_of(u), state_rest=start, x_d=x_d, ctrl=ctrl,
                              P=P_ss)
        start[:z.size] = z
        return -value

    nominal = -objective(np.zeros(free.size))
    best = minimize(objective, np.zeros(free.size), method="L-BFGS-B",
                    bounds=[(-1.0, 1.0)] * free.size, options={"eps": 1e-6, "maxiter": 50})
    theta = theta_of(best.x)
    return {"theta": theta, "mse_predicted": -float(best.fun), "mse_nominal": nominal,
            "status": f"L-BFGS-B: {best.message}", "scenario": rest,
            "box_position": (theta - th0) / np.where(hw > 0, hw, 1)}


def _settled_state(gen, scenario, law, ctrl, x_d):
    """The loop state after 2 s of the noise-free loop at rest (the observer settled)."""
    lay = gen.manifest["layouts"]
    sim = gen.fast(f"closed_loop_sim_{law}")
    chunk, n = lay["chunk"], gen.n
    s = initial_state(gen, scenario, x_d)
    zeros = {k: np.zeros((size, chunk)) for k, size in
             (("qddot_d", n), ("v", n), ("w", n * lay["n_sub"]))}
    for _ in range(2):
        s = sim(s0=s, x_d=np.tile(x_d[:, None], chunk), **zeros, ctrl=ctrl,
                theta_plant=gen.theta_nominal, theta=gen.theta_nominal)["s"][:, -1]
    return s


def _steady_observer(gen, scenario, law, ctrl, x_d):
    """Run the noise-free loop at rest for 2 s: the observer covariance P and state settle."""
    s = _settled_state(gen, scenario, law, ctrl, x_d)
    n2 = 2 * gen.n
    return s[2 * n2:2 * n2 + n2 * n2], s[:2 * n2]
