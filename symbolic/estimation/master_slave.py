"""Master–slave teleoperation with a random environment force (thesis Ch. 6).

The slave's exact discrete model (6.9), driven by the master's inverse-dynamics torque and a
PD error torque, and the per-sample regression terms of its likelihood (6.26–6.27). The
regression is generated in whitened form — Y⁻¹ξ and Y⁻¹X, which need no matrix inverse since
Y ∝ M(q_s)⁻¹ — so the normal equations over N samples accumulate in compiled code.
"""

from __future__ import annotations

import casadi as ca

from itogen.symbolic.dynamics import linalg
from itogen.symbolic.entries import Entry, map_entry, mapaccum_entry
from itogen.symbolic.stochastic import sde

#: Samples per generated ``slave_sim`` call and per normal-equation accumulation.
CHUNK = 10000


def _symbols(ws):
    n = ws.n
    return {
        "qs0": ca.SX.sym("qs0", n), "qs1": ca.SX.sym("qs1", n), "qs2": ca.SX.sym("qs2", n),
        "qm0": ca.SX.sym("qm0", n), "qm1": ca.SX.sym("qm1", n), "qm2": ca.SX.sym("qm2", n),
        "tau2": ca.SX.sym("tau_mo2", n), "W2": ca.SX.sym("W2", n),
        "Kp": ca.SX.sym("Kp", n, n), "Kd": ca.SX.sym("Kd", n, n),
        "dt": ca.SX.sym("dt"), "sigma_e": ca.SX.sym("sigma_e"),
        "theta": ca.SX.sym("theta", ws.n_theta),
    }


def master_torque(ws, qm0, qm1, qm2, dt, theta):
    """τ_mo[n+2] for which q_s ≡ q_m solves the noise-free slave model (6.9).

    .. math:: \\tau_{mo}[n+2] = M(q_m[n]) \\frac{q_m[n+2] - 2q_m[n+1] + q_m[n]}{\\Delta^2}
              + N(q_m[n], (q_m[n+1] - q_m[n])/\\Delta)

    This is the master's inverse dynamics (6.1) discretised exactly as the slave's (6.9); the
    thesis's (6.3) uses shifted indices, which would leave an O(Δ) forcing in δq.
    """
    v = (qm1 - qm0) / dt
    M = _effective_mass(ws, qm0, v, dt, theta)      # M + ΔD: the slave's step (see below)
    N = ws.function("N")(qm0, v, theta)
    return M @ (qm2 - 2 * qm1 + qm0) / dt**2 + N


def _effective_mass(ws, q, v, dt, theta):
    """M + ΔD: the mass matrix of a step of Δ that takes the friction D = ∂N_f/∂q̇ at its end
    (M itself for a model without friction: D is then structurally zero)."""
    M = ws.function("M")(q, theta)
    D = ws.function("friction_jac")(q, v, theta)
    return M if D.nnz() == 0 else M + dt * D


def _forward(ws, q, qdot, tau, dt, theta):
    """(M + ΔD)⁻¹(τ − N(q, q̇)): the step's acceleration, the friction taken implicitly (the
    lower half of the psi_implicit kernel; M⁻¹(τ − N) without friction)."""
    return ws.function("psi_implicit")(ca.vertcat(q, qdot), tau, dt, theta)[ws.n:]


def slave_update(ws, s):
    r"""q_s[n+2] by eq. (6.9), as one forward-dynamics call at (q_s[n], Δq_s[n+1]/Δ).

    .. math:: q_s[n+2] = 2q_s[n+1] - q_s[n] + \Delta^2\psi_1 - \Delta^2 L (K_p\delta q[n]
              + K_d(\delta q[n+1]-\delta q[n])/\Delta)
              + \psi_2(\sigma_E\Delta^{3/2} W[n+2] + \Delta^2\tau_{mo}[n+2])

    With ψ₁ = −M_s⁻¹N_s, ψ₂ = M_s⁻¹ and L = M_s⁻¹M_m this is
    2q_s[n+1] − q_s[n] + Δ² M_s⁻¹(τ_eff − N_s), τ_eff = τ_mo − M_m e + σ_E Δ^{−½} W. The
    friction is taken at the end of the step (M_s + ΔD for M_s, D = ∂N_f/∂q̇): (6.9) as printed
    is explicit in it and diverges once a joint's M⁻¹DΔ > 2 (a URDF's damped wrist); without
    friction this is (6.9) exactly.
    """
    dt, theta = s["dt"], s["theta"]
    dq0, dq1 = s["qs0"] - s["qm0"], s["qs1"] - s["qm1"]
    Mm = ws.function("M")(s["qm0"], theta)
    e = s["Kp"] @ dq0 + s["Kd"] @ (dq1 - dq0) / dt                 # −e of (6.4), δq = q_s − q_m
    tau_eff = s["tau2"] - Mm @ e + s["sigma_e"] * s["W2"] / ca.sqrt(dt)
    F = _forward(ws, s["qs0"], (s["qs1"] - s["qs0"]) / dt, tau_eff, dt, theta)
    return 2 * s["qs1"] - s["qs0"] + dt**2 * F                      # Eq. (6.9)


def slave_step_function(ws) -> ca.Function:
    """``slave_step(q, qm0, qm1, tau_mo2, W2, Kp, Kd, dt, sigma_e, theta) -> q_next`` with the
    state q = [q_s[n]; q_s[n+1]] and q_next = [q_s[n+1]; q_s[n+2]]."""
    n = ws.n
    s = _symbols(ws)
    state = ca.vertcat(s["qs0"], s["qs1"])
    qs2 = slave_update(ws, s)
    return ca.Function(
        "slave_step",
        [state, s["qm0"], s["qm1"], s["tau2"], s["W2"], s["Kp"], s["Kd"], s["dt"],
         s["sigma_e"], s["theta"]],
        [ca.vertcat(state[n:], qs2)],
        ["q", "qm0", "qm1", "tau_mo2", "W2", "Kp", "Kd", "dt", "sigma_e", "theta"], ["q_next"])


def slave_sim_function(ws, chunk=CHUNK) -> ca.Function:
    """``slave_sim``: ``chunk`` steps of :func:`slave_step_function` by ``mapaccum``.

    Inputs q0 = [q_s[0]; q_s[1]], qm0, qm1, tau_mo2, W2 (n × chunk each), Kp, Kd, dt,
    sigma_e, theta; output the state after each step (its last column continues the run).
    """
    step = slave_step_function(ws)
    acc = step.mapaccum("slave_sim_acc", chunk)
    args = [ca.MX.sym(step.name_in(i), step.size1_in(i), chunk) if 1 <= i <= 4
            else ca.MX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in())]
    names = ["q0", *(step.name_in(i) for i in range(1, step.n_in()))]
    return ca.Function("slave_sim", args, [acc(*args)], names, ["q"])


def regression_expr(ws, s):
    """ξ[n+2], X[n], Y[n] of eq. (6.26) as printed (with the sign of X fixed)."""
    n, dt, theta = ws.n, s["dt"], s["theta"]
    Mm = ws.function("M")(s["qm0"], theta)
    v = (s["qs1"] - s["qs0"]) / dt
    psi1 = _forward(ws, s["qs0"], v, ca.SX.zeros(n), dt, theta)   # −M_s⁻¹ N_s
    psi2 = linalg.spd_solve(_effective_mass(ws, s["qs0"], v, dt, theta), ca.SX.eye(n))   # M_s⁻¹
    L = psi2 @ Mm
    dq0, dq1 = s["qs0"] - s["qm0"], s["qs1"] - s["qm1"]
    xi = (s["qs2"] - 2 * s["qs1"] + s["qs0"] - dt**2 * psi1 - dt**2 * psi2 @ s["tau2"])
    Phi = ca.kron(ca.vertcat(dq0, (dq1 - dq0) / dt).T, ca.SX.eye(n))
    X = -dt**2 * L @ Phi
    Y = s["sigma_e"] * dt**1.5 * psi2
    return xi, X, Y


def whitened_expr(ws, s):
    r"""Y₀⁻¹ξ and the factors of Y₀⁻¹X = c M_m (vᵀ ⊗ I), Y₀ = Δ^{3/2} M_s⁻¹ (σ_E factored
    out), with no inverse:

    .. math:: \tilde\xi = \Delta^{-3/2}[M_s(q_s[n+2] - 2q_s[n+1] + q_s[n])
              + \Delta^2 (N_s - \tau_{mo}[n+2])],\quad \tilde X = -\Delta^{1/2} M_m \Phi

    with M_s + ΔD for M_s where the slave's step takes friction implicitly (:func:`slave_update`).
    Returns ``(xi_w, c, Mm, v)`` with Φ = vᵀ ⊗ I, v = [δq[n]; (δq[n+1] − δq[n])/Δ].
    """
    dt, theta = s["dt"], s["theta"]
    vs = (s["qs1"] - s["qs0"]) / dt
    Ms = _effective_mass(ws, s["qs0"], vs, dt, theta)
    Mm = ws.function("M")(s["qm0"], theta)
    Ns = ws.function("N")(s["qs0"], vs, theta)
    dq0, dq1 = s["qs0"] - s["qm0"], s["qs1"] - s["qm1"]
    xi_w = (Ms @ (s["qs2"] - 2 * s["qs1"] + s["qs0"]) + dt**2 * (Ns - s["tau2"])) / dt**1.5
    return xi_w, -ca.sqrt(dt), Mm, ca.vertcat(dq0, (dq1 - dq0) / dt)


def linearized_whitened_expr(ws, s):
    """The thesis's linearised AR(2) regression (6.13–6.24), whitened by C⁻¹ ∝ M(q_m[n]).

    χ[n+2] = δq[n+2] − A[n] δq[n+1] − B[n] δq[n] = −α δq[n+1] − β δq[n] + C W, with A, B the
    exact Jacobians of the K = 0 update g = 2q_s[n+1] − q_s[n] + Δ²F(q_s[n], v, τ) at
    q_s = q_m, from psi_jac's [F_q F_v]: A = 2I + ΔF_v, B = −I + Δ²F_q − ΔF_v;
    C = σ_E Δ^{3/2} M(q_m[n])⁻¹. Unknowns [vec α; vec β], α = Δ K_d, β = Δ² K_p − Δ K_d.
    With friction taken implicitly, M + ΔD whitens, and the implicit map's Jacobians are
    (M + ΔD)⁻¹M [F_q F_v] (exact when M and D do not vary with q; the linearisation is the
    thesis's approximation anyway, biased O(δq)).
    Returns ``(r, c, Mm, v)`` as :func:`whitened_expr` does.
    """
    n, dt, theta = ws.n, s["dt"], s["theta"]
    I = ca.SX.eye(n)
    x_m = ca.vertcat(s["qm0"], (s["qm1"] - s["qm0"]) / dt)
    J = sde.drift_jacobian(ws, x_m, s["tau2"], theta)[n:, :]
    Mm = ws.function("M")(s["qm0"], theta)
    M_eff = _effective_mass(ws, s["qm0"], x_m[n:], dt, theta)
    J = J if M_eff is Mm else linalg.spd_solve(M_eff, Mm @ J)
    A = 2 * I + dt * J[:, n:]
    B = -I + dt**2 * J[:, :n] - dt * J[:, n:]
    g_m = 2 * s["qm1"] - s["qm0"] + dt**2 * _forward(ws, s["qm0"], x_m[n:], s["tau2"], dt,
                                                      theta)
    dq0, dq1, dq2 = s["qs0"] - s["qm0"], s["qs1"] - s["qm1"], s["qs2"] - s["qm2"]
    chi = dq2 - (g_m - s["qm2"]) - A @ dq1 - B @ dq0      # Eq. (6.15) with K moved right
    return M_eff @ chi / dt**1.5, -dt**-1.5, Mm, ca.vertcat(dq1, dq0)


def _regression_inputs(s):
    keys = ["qs0", "qs1", "qs2", "qm0", "qm1", "qm2", "tau2", "dt", "theta"]
    names = ["qs0", "qs1", "qs2", "qm0", "qm1", "qm2", "tau_mo2", "dt", "theta"]
    return [s[k] for k in keys], names


def normal_equations_function(ws, *, linearized=False) -> ca.Function:
    """Per-sample contributions to the σ_E-free normal equations of (6.29):

    J₀ = Σ X̃ᵀX̃, b₀ = Σ X̃ᵀξ̃, c₀ = Σ ξ̃ᵀξ̃, so κ̂ = J₀⁻¹b₀, J = J₀/σ_E² and the residual
    Σ‖ξ̃ − X̃κ̂‖² = c₀ − 2κ̂ᵀb₀ + κ̂ᵀJ₀κ̂ (whitened by Y₀ = Δ^{3/2} M_s⁻¹ = Y/σ_E, Y of (6.26)).
    ``linearized=True`` gives the same for the thesis's AR(2) regression (6.13–6.24).
    """
    s = _symbols(ws)
    r, c, Mm, v = (linearized_whitened_expr if linearized else whitened_expr)(ws, s)
    # X̃ = c M_m (vᵀ ⊗ I): X̃ᵀX̃ = c² (v vᵀ) ⊗ (M_mᵀM_m), X̃ᵀξ̃ = c v ⊗ (M_mᵀ ξ̃) — (2n²)²
    # products, not the (2n²)² × n of a generic product.
    w = c * v
    J0 = ca.kron(w @ w.T, Mm.T @ Mm)
    b0 = ca.kron(w, Mm.T @ r)
    inputs, names = _regression_inputs(s)
    name = "linearized_normal_equations" if linearized else "normal_equations"
    return ca.Function(name, inputs, [J0, b0, ca.dot(r, r)], names, ["J0", "b0", "c0"],
                       {"cse": True})


#: Samples per inner block of :func:`accumulate`: CasADi builds a reducing serial map in a
#: time that grows with the square of its length (77 s for 10⁴ samples of the 6-joint normal
#: equations), so the sum runs as a map of ACCUMULATE_BLOCK-sample maps (0.09 s).
ACCUMULATE_BLOCK = 100


#: The inputs every sample of a record shares.
SHARED = ("dt", "theta")


def _map(fn, name, n, reduce_in, reduce_out=()):
    """``fn.map`` by port names."""
    return fn.map(name, "serial", n, [fn.index_in(k) for k in reduce_in],
                  [fn.index_out(k) for k in reduce_out])


def accumulate(fn: ca.Function, chunk=CHUNK, block=ACCUMULATE_BLOCK) -> ca.Function:
    """Sum a per-sample Function over ``chunk`` samples (dt and θ shared) in generated code."""
    inner = _map(fn, f"{fn.name()}_block", block, SHARED, fn.name_out())
    return _map(inner, f"{fn.name()}_sum", chunk // block, SHARED, fn.name_out())


def residual_function(ws) -> ca.Function:
    """``whitened_residual(…, kappa) -> r`` = ξ̃ − X̃κ = σ_E Ŵ[n+2] (eq. 6.31, whitened)."""
    s = _symbols(ws)
    n = ws.n
    kappa = ca.SX.sym("kappa", 2 * n**2)
    r, c, Mm, v = whitened_expr(ws, s)
    fit = c * Mm @ (ca.reshape(kappa, n, 2 * n) @ v)             # X̃κ = c M_m [K_p K_d] v
    inputs, names = _regression_inputs(s)
    return ca.Function("whitened_residual", [*inputs[:7], kappa, *inputs[7:]], [r - fit],
                       [*names[:7], "kappa", *names[7:]], ["r"])


def regression_function(ws) -> ca.Function:
    """``regression_terms(…, sigma_e, dt, theta) -> (xi, X, Y)``, eq. (6.26) as printed (sign
    of X fixed)."""
    s = _symbols(ws)
    xi, X, Y = regression_expr(ws, s)
    inputs, names = _regression_inputs(s)
    return ca.Function("regression_terms", [*inputs[:7], s["sigma_e"], *inputs[7:]], [xi, X, Y],
                       [*names[:7], "sigma_e", *names[7:]], ["xi", "X", "Y"])


def master_torque_function(ws) -> ca.Function:
    """``master_torque(qm0, qm1, qm2, dt, theta) -> tau_mo2`` (see :func:`master_torque`)."""
    s = _symbols(ws)
    tau = master_torque(ws, s["qm0"], s["qm1"], s["qm2"], s["dt"], s["theta"])
    return ca.Function("master_torque", [s["qm0"], s["qm1"], s["qm2"], s["dt"], s["theta"]],
                       [tau], ["qm0", "qm1", "qm2", "dt", "theta"], ["tau_mo2"])


def error_model_function(ws) -> ca.Function:
    """``slave_error_model(qm, qm_dot, Kp, Kd, dt, sigma_e, theta) -> (A, G)`` of (6.43–6.44).

    The linearised error state δ = [δq; δq̇] at a fixed master point:
    δ[n+1] = A δ[n] + G W, A = [[I, ΔI], [Δ(Ψ₁₁ − K_p), I + Δ(Ψ₁₂ − K_d)]],
    G = σ_E √Δ [0; ψ₂], with Ψ₁₁, Ψ₁₂ the exact Jacobians of ψ₁ = −M⁻¹N (psi_jac at τ = 0).
    """
    n = ws.n
    q, qdot = ca.SX.sym("qm", n), ca.SX.sym("qm_dot", n)
    Kp, Kd = ca.SX.sym("Kp", n, n), ca.SX.sym("Kd", n, n)
    dt, sigma_e = ca.SX.sym("dt"), ca.SX.sym("sigma_e")
    theta = ca.SX.sym("theta", ws.n_theta)
    J = sde.drift_jacobian(ws, ca.vertcat(q, qdot), ca.SX.zeros(n), theta)[n:, :]
    I = ca.SX.eye(n)
    M = ws.function("M")(q, theta)
    M_eff = _effective_mass(ws, q, qdot, dt, theta)
    Kp_, Kd_ = Kp, Kd
    if M_eff is not M:      # friction taken implicitly: the step's (M + ΔD)⁻¹M on J and K
        J = linalg.spd_solve(M_eff, M @ J)
        K = linalg.spd_solve(M_eff, M @ ca.horzcat(Kp, Kd))
        Kp_, Kd_ = K[:, :n], K[:, n:]
    A = ca.vertcat(ca.horzcat(I, dt * I),
                   ca.horzcat(dt * (J[:, :n] - Kp_), I + dt * (J[:, n:] - Kd_)))  # Eq. (6.44)
    G = sigma_e * ca.sqrt(dt) * ca.vertcat(ca.SX.zeros(n, n),
                                           linalg.spd_solve(M_eff, ca.SX.eye(n)))
    return ca.Function("slave_error_model", [q, qdot, Kp, Kd, dt, sigma_e, theta], [A, G],
                       ["qm", "qm_dot", "Kp", "Kd", "dt", "sigma_e", "theta"], ["A", "G"])


def generated(ws, *, sx_only: bool = False) -> dict[str, list]:
    """The ``estimation`` group (Chapter 6): the per-sample Functions, then (unless
    ``sx_only``) their maps over chunks of a record."""
    step, tau, res = slave_step_function(ws), master_torque_function(ws), residual_function(ws)
    normal = [normal_equations_function(ws, linearized=lin) for lin in (False, True)]
    entries = [Entry(tau), Entry(regression_function(ws)), Entry(error_model_function(ws)),
               Entry(step), Entry(res), *(Entry(ne) for ne in normal)]
    if not sx_only:
        entries += [map_entry(tau, _map(tau, "master_torque_map", CHUNK, SHARED), CHUNK, SHARED),
                    mapaccum_entry(step, slave_sim_function(ws), CHUNK),
                    map_entry(res, _map(res, "whitened_residual_map", CHUNK, ("kappa", *SHARED)),
                              CHUNK, ("kappa", *SHARED))]
        entries += [map_entry(ne, accumulate(ne), CHUNK, SHARED, ne.name_out(), ACCUMULATE_BLOCK)
                    for ne in normal]
    return {"estimation": entries}
