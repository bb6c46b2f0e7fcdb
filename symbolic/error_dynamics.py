"""Error dynamics and mean-square error of the closed loop (thesis Ch. 5, SPEC §6).

Two descriptions of ξ = [e; k] = [x − x̂; x − x_d]:

* the thesis's drift matrix A_t (5.9), its noise map G̃_ξ and parameter input −[0; psi_θ]δθ,
  as printed;
* the exact linearisation of one closed-loop sample (plant, observer, controller) by CasADi,
  propagated along the noise-free trajectory of the perturbed loop: the covariance
  Σ_{k+1} = Φ_k Σ_k Φ_kᵀ + Γ_k Γ_kᵀ (the discrete Lyapunov recursion of Σ̇ = AΣ + ΣAᵀ + G̃G̃ᵀ)
  and the mean error, whose square is the δθ term.

The predicted E‖ξ‖² over a horizon is a generated Function of the gains (ω0, ζ0 in ``ctrl``)
and of the robot's θ, so its gradients come from automatic differentiation.
"""

from __future__ import annotations

import casadi as ca

from symbolic import closed_loop, control, kernels, observer

#: Samples of the generated mean-square-error horizon (10 s at 1 kHz, the scenarios' length).
HORIZON = 10000
#: Laws whose error dynamics are generated (the literal thesis law diverges; workbook has
#: no EKF).
LAWS = ("fixed", "lyapunov")


def printed_error_dynamics_function(model) -> ca.Function:
    """``error_dynamics_printed(x_hat, tau, K_tilde, L, sigma_w, sigma_v, theta) -> (A, G_xi,
    psi_theta)``, eq. (5.9) as printed.

    .. math:: A_t = \\begin{bmatrix} \\psi' - L_t H & \\tilde K_t \\\\ 0 & -\\psi' - \\tilde K_t
              \\end{bmatrix},\\quad \\tilde G_\\xi = \\begin{bmatrix} \\tilde G & -\\sigma_v L_t
              \\\\ -\\tilde G & 0 \\end{bmatrix}

    ``L`` is the continuous observer gain (2n × n); ``psi_theta`` = ∂psi/∂θ (2n × p).
    """
    n, n2 = model.n, 2 * model.n
    x_hat, tau = ca.SX.sym("x_hat", n2), ca.SX.sym("tau", n)
    K_tilde, L = ca.SX.sym("K_tilde", n2, n2), ca.SX.sym("L", n2, n)
    sigma_w, sigma_v = ca.SX.sym("sigma_w"), ca.SX.sym("sigma_v")
    theta = ca.SX.sym("theta", len(model.param_names))
    psi = model.casadi_function("psi")(x_hat, tau, theta)
    J = ca.jacobian(psi, x_hat)
    H = observer.measurement_matrix(n)
    A = ca.vertcat(ca.horzcat(J - L @ H, K_tilde),
                   ca.horzcat(ca.SX.zeros(n2, n2), -J - K_tilde))             # Eq. (5.9)
    Gt = observer.G_tilde(model, x_hat[:n], sigma_w, theta)
    G_xi = ca.vertcat(ca.horzcat(Gt, -sigma_v * L), ca.horzcat(-Gt, ca.SX.zeros(n2, n)))
    return ca.Function("error_dynamics_printed",
                       [x_hat, tau, K_tilde, L, sigma_w, sigma_v, theta],
                       [A, G_xi, ca.jacobian(psi, theta)],
                       ["x_hat", "tau", "K_tilde", "L", "sigma_w", "sigma_v", "theta"],
                       ["A", "G_xi", "psi_theta"])


def _xi_transform(n2):
    """T with ξ = T [x; x̂] − [0; x_d]: e = x − x̂, k = x − x_d."""
    I, Z = ca.DM.eye(n2), ca.DM.zeros(n2, n2)
    return ca.vertcat(ca.horzcat(I, -I), ca.horzcat(I, Z))


@kernels.cached
def mse_step_function(law, model) -> ca.Function:
    """``mse_step_<law>``: one sample of the noise-free loop and of the covariance of [x; x̂].

    State ``[s; vec Σ]`` (Σ of z = [x; x̂_prior], 4n × 4n); per sample x_d, q̈_d; ``ctrl``,
    ``theta_plant``, ``theta``. Outputs the next state, the sample's E‖ξ‖² split into the
    covariance part Tr(TΣTᵀ) and the mean part ‖ξ̄‖², and the linearisation Φ (of z) and Γ
    (of the noise).
    """
    n, n2 = model.n, 2 * model.n
    step = closed_loop.closed_loop_step_function(law, model)
    ns = step.sparsity_in(0).shape[0]
    s = ca.SX.sym("s", ns)
    Sigma = ca.SX.sym("Sigma", 2 * n2, 2 * n2)
    x_d, qddot_d = ca.SX.sym("x_d", n2), ca.SX.sym("qddot_d", n)
    noise = ca.SX.sym("noise", step.sparsity_in(3).shape[0] + step.sparsity_in(4).shape[0])
    ctrl = ca.SX.sym("ctrl", step.sparsity_in(5).shape[0])
    theta_plant = ca.SX.sym("theta_plant", len(model.param_names))
    theta = ca.SX.sym("theta", len(model.param_names))
    v, w = noise[:n], noise[n:]
    s_next, _ = step(s, x_d, qddot_d, v, w, ctrl, theta_plant, theta)
    z, z_next = s[: 2 * n2], s_next[: 2 * n2]            # [x; x̂] lead the loop state
    Phi = ca.substitute(ca.jacobian(z_next, z), noise, ca.DM.zeros(noise.shape))
    Gamma = ca.substitute(ca.jacobian(z_next, noise), noise, ca.DM.zeros(noise.shape))
    s_free = ca.substitute(s_next, noise, ca.DM.zeros(noise.shape))
    T = _xi_transform(n2)
    xi_mean = T @ z - ca.vertcat(ca.DM.zeros(n2, 1), x_d)
    cov_part = ca.trace(T @ Sigma @ T.T)
    Sigma_next = Phi @ Sigma @ Phi.T + Gamma @ Gamma.T
    suffix = control.function_suffix(law, "cd-ekf")
    return kernels.function(
        f"mse_step_{suffix}",
        [ca.vertcat(s, ca.vec(Sigma)), x_d, qddot_d, ctrl, theta_plant, theta],
        [ca.vertcat(s_free, ca.vec((Sigma_next + Sigma_next.T) / 2)), cov_part,
         ca.sumsqr(xi_mean), Phi, Gamma],
        ["state", "x_d", "qddot_d", "ctrl", "theta_plant", "theta"],
        ["state_next", "mse_cov", "mse_mean", "Phi", "Gamma"])


@kernels.cached
def mse_step_core_function(law, model) -> ca.Function:
    """``mse_step_<law>_core``: mse_step without its Φ and Γ outputs, the horizon's base
    (a mapaccum builds every output of its base for every sample: 3.0 s for 10⁴ samples with
    them, 1.25 s without)."""
    step = mse_step_function(law, model)
    args = [ca.SX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(step.n_in())]
    return ca.Function(f"{step.name()}_core", args, step.call(args)[:3],
                       [step.name_in(i) for i in range(step.n_in())],
                       [step.name_out(i) for i in range(3)])


def mse_horizon_function(law, model, horizon=HORIZON) -> ca.Function:
    """``mse_horizon_<law>``: E‖ξ‖² predicted at every sample of a horizon, by ``mapaccum``.

    Inputs: the initial state [s0; vec Σ0], x_d (2n × K), q̈_d (n × K), ctrl, theta_plant,
    theta. Outputs the covariance and mean parts per sample (1 × K each) and the state after
    each sample (the forward sweep of :func:`mse_adjoint_function`).
    """
    step = mse_step_core_function(law, model)
    acc = step.mapaccum(f"{step.name()}_acc", horizon)
    state0 = ca.MX.sym("state0", step.sparsity_in(0))
    x_d = ca.MX.sym("x_d", step.size1_in(1), horizon)
    qddot_d = ca.MX.sym("qddot_d", step.size1_in(2), horizon)
    ctrl = ca.MX.sym("ctrl", step.sparsity_in(3))
    theta_plant = ca.MX.sym("theta_plant", step.sparsity_in(4))
    theta = ca.MX.sym("theta", step.sparsity_in(5))
    states, cov, mean = acc(state0, x_d, qddot_d, ctrl, theta_plant, theta)
    suffix = control.function_suffix(law, "cd-ekf")
    return ca.Function(f"mse_horizon_{suffix}", [state0, x_d, qddot_d, ctrl, theta_plant, theta],
                       [cov, mean, states],
                       ["state0", "x_d", "qddot_d", "ctrl", "theta_plant", "theta"],
                       ["mse_cov", "mse_mean", "state"])


@kernels.cached
def mse_vjp_function(law, model) -> ca.Function:
    r"""``mse_vjp_<law>``: one backward sample of the adjoint of J = Σ_k w_k Tr(TΣ_kTᵀ).

    With the carry c = [λ; g_ctrl; g_θ] and λ_{k+1} the adjoint of the state after sample k:

    .. math:: \lambda_k = w_k \partial_s c_k + \lambda_{k+1}^T \partial_s F,\quad
              g \mathrel{+}= w_k \partial_p c_k + \lambda_{k+1}^T \partial_p F

    for p = ctrl and θ_plant; the gradient is the carry after the sweep from k = K−1 to 0.
    """
    step = mse_step_function(law, model)
    ns, n_ctrl, p = step.size1_in(0), step.size1_in(3), step.size1_in(4)
    carry = ca.SX.sym("carry", ns + n_ctrl + p)
    state, x_d, qddot_d = ca.SX.sym("state", ns), ca.SX.sym("x_d", step.size1_in(1)), \
        ca.SX.sym("qddot_d", step.size1_in(2))
    weight, ctrl = ca.SX.sym("weight"), ca.SX.sym("ctrl", n_ctrl)
    theta_plant, theta = ca.SX.sym("theta_plant", p), ca.SX.sym("theta", p)
    nxt, cov, _, _, _ = step(state, x_d, qddot_d, ctrl, theta_plant, theta)
    J = weight * cov + ca.dot(carry[:ns], nxt)
    wrt = ca.vertcat(state, ctrl, theta_plant)
    carry_next = ca.gradient(J, wrt) + ca.vertcat(ca.DM.zeros(ns), carry[ns:])
    suffix = control.function_suffix(law, "cd-ekf")
    return kernels.function(f"mse_vjp_{suffix}",
                            [carry, state, x_d, qddot_d, weight, ctrl, theta_plant, theta],
                            [carry_next], ["carry", "state", "x_d", "qddot_d", "weight", "ctrl",
                                           "theta_plant", "theta"], ["carry_next"])


def mse_adjoint_function(law, model, horizon=HORIZON) -> ca.Function:
    """``mse_adjoint_<law>``: the backward sweep of :func:`mse_vjp_function` by ``mapaccum``.

    Its columns run backwards in time: the caller gives the states entering samples
    K−1 … 0 (from ``mse_horizon``'s forward sweep), their references and weights in that
    order, and reads the gradient with respect to ``ctrl`` and ``theta_plant`` from the last
    carry. One forward and one backward sweep replace reverse AD through the 10⁴-sample
    ``mapaccum`` (issue 9: 5.3 MB of C before).
    """
    vjp = mse_vjp_function(law, model)
    acc = vjp.mapaccum(f"{vjp.name()}_acc", horizon)
    args = [ca.MX.sym(vjp.name_in(i), vjp.size1_in(i), horizon) if 1 <= i <= 4
            else ca.MX.sym(vjp.name_in(i), vjp.sparsity_in(i)) for i in range(vjp.n_in())]
    names = ["carry0", *(vjp.name_in(i) for i in range(1, vjp.n_in()))]
    carry = acc(*args)
    suffix = control.function_suffix(law, "cd-ekf")
    return ca.Function(f"mse_adjoint_{suffix}", args, [carry[:, -1]], names, ["carry"])


def steady_state_function(law, model) -> ca.Function:
    """``steady_state_<law>(x, p) -> (mse, g)``: the steady-state E‖ξ‖² of the loop at rest
    and the equilibrium residual, for the worst-case problem over the robot's θ.

    At a reference at rest (x_d, q̈_d = 0) with the observer covariance P held at its steady
    value, the loop has an equilibrium z* = F(z*) of z = [x; x̂]; linearised there,
    Σ = ΦΣΦᵀ + ΓΓᵀ is solved in vectorised form, (I − Φ⊗Φ) vec Σ = vec ΓΓᵀ, and
    E‖ξ‖² = Tr(TΣTᵀ) + ‖ξ(z*)‖². Variables ``x = [θ_plant; z*]``, ``g = z* − F(z*)``,
    parameters ``p = [vec P; x_d; ctrl; theta]``. (Its exact Jacobian, through the
    linearisation and the 64 × 64 solve, generates to ~30 MB of C; the worst-case problem
    takes finite differences of the compiled function instead.)
    """
    n, n2 = model.n, 2 * model.n
    step = closed_loop.closed_loop_step_function(law, model)
    ns, p_count = step.sparsity_in(0).shape[0], len(model.param_names)
    n_ctrl = step.sparsity_in(5).shape[0]
    z = ca.SX.sym("z", 2 * n2)
    P = ca.SX.sym("P", n2 * n2)
    x_d = ca.SX.sym("x_d", n2)
    ctrl, theta_plant = ca.SX.sym("ctrl", n_ctrl), ca.SX.sym("theta_plant", p_count)
    theta = ca.SX.sym("theta", p_count)
    rest = ca.DM.zeros(ns - 2 * n2 - n2 * n2)          # aux, τ_prev, K_prev (unused at rest)
    state = ca.vertcat(z, P, rest, ca.DM.zeros((2 * n2) ** 2))   # Σ = 0: only F, Φ, Γ used
    # The linearisation is mse_step's (one set of derivative kernels for both).
    s_next, _, _, Phi, Gamma = mse_step_function(law, model)(state, x_d, ca.DM.zeros(n), ctrl,
                                                             theta_plant, theta)
    lin = ca.Function("steady_lin", [z, P, x_d, ctrl, theta_plant, theta],
                      [s_next[: 2 * n2], Phi, Gamma])
    # MX, so that the 64 × 64 solve is one linear-solver node ("qr" is code-generated).
    x = ca.MX.sym("x", p_count + 2 * n2)
    p = ca.MX.sym("p", n2 * n2 + n2 + n_ctrl + p_count)
    thm, zm = x[:p_count], x[p_count:]
    Pm, xdm = p[: n2 * n2], p[n2 * n2: n2 * n2 + n2]
    cm, tm = p[n2 * n2 + n2: n2 * n2 + n2 + n_ctrl], p[n2 * n2 + n2 + n_ctrl:]
    Fz, Phi_m, Gamma_m = lin(zm, Pm, xdm, cm, thm, tm)
    m = (2 * n2) ** 2
    vec_sigma = ca.solve(ca.MX.eye(m) - ca.kron(Phi_m, Phi_m), ca.vec(Gamma_m @ Gamma_m.T), "qr")
    T = _xi_transform(n2)
    Sigma = ca.reshape(vec_sigma, 2 * n2, 2 * n2)
    xi = T @ zm - ca.vertcat(ca.DM.zeros(n2, 1), xdm)
    mse = ca.trace(T @ Sigma @ T.T) + ca.sumsqr(xi)
    suffix = control.function_suffix(law, "cd-ekf")
    return ca.Function(f"steady_state_{suffix}", [x, p], [mse, zm - Fz], ["x", "p"],
                       ["mse", "g"])
