"""Error dynamics and mean-square error of the closed loop (thesis Ch. 5).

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

from itogen.symbolic import kernels
from itogen.symbolic.control import closed_loop
from itogen.symbolic.entries import Entry, Fallback, mapaccum_entry
from itogen.symbolic.sensitivity.linearisation import chained_mse_step_function, xi_transform
from itogen.symbolic.stochastic.observers.common import G_tilde, measurement_matrix

#: The group of the adjoint sweep (the gradient), beside ``sensitivity``.
ADJOINT_GROUP = "sensitivity_adjoint"
#: Samples of the generated mean-square-error horizon (10 s at 1 kHz, the scenarios' length).
HORIZON = 10000
#: Laws whose error dynamics are generated (the literal thesis law diverges; workbook has
#: no EKF).
LAWS = ("fixed", "lyapunov")
#: The outputs of ``mse_step_<law>_core``, the horizon's base: mse_step without Φ and Γ.
CORE_OUTPUTS = ("state_next", "mse_cov", "mse_mean")
#: The outputs of ``mse_horizon_<law>``, and the core outputs they are.
HORIZON_OUTPUTS = ("mse_cov", "mse_mean", "state")
CORE_OUTPUTS_OF_HORIZON = ("mse_cov", "mse_mean", "state_next")


def printed_error_dynamics_function(ws) -> ca.Function:
    """``error_dynamics_printed(x_hat, tau, K_tilde, L, sigma_w, sigma_a, sigma_v, theta) ->
    (A, G_xi, psi_theta)``, eq. (5.9) as printed.

    .. math:: A_t = \\begin{bmatrix} \\psi' - L_t H & \\tilde K_t \\\\ 0 & -\\psi' - \\tilde K_t
              \\end{bmatrix},\\quad \\tilde G_\\xi = \\begin{bmatrix} \\tilde G & -\\sigma_v L_t
              \\\\ -\\tilde G & 0 \\end{bmatrix}

    ``L`` is the continuous observer gain (2n × n); ``psi_theta`` = ∂psi/∂θ (2n × p).
    """
    n, n2 = ws.n, 2 * ws.n
    x_hat, tau = ca.SX.sym("x_hat", n2), ca.SX.sym("tau", n)
    K_tilde, L = ca.SX.sym("K_tilde", n2, n2), ca.SX.sym("L", n2, n)
    sigma_w, sigma_v = ca.SX.sym("sigma_w", n, n), ca.SX.sym("sigma_v")
    sigma_a = ca.SX.sym("sigma_a")
    theta = ca.SX.sym("theta", ws.n_theta)
    psi = ws.function("psi")(x_hat, tau, theta)
    J = ca.jacobian(psi, x_hat)
    H = measurement_matrix(n)
    A = ca.vertcat(ca.horzcat(J - L @ H, K_tilde),
                   ca.horzcat(ca.SX.zeros(n2, n2), -J - K_tilde))             # Eq. (5.9)
    Gt = G_tilde(ws, x_hat[:n], sigma_w, sigma_a, theta)
    G_xi = ca.vertcat(ca.horzcat(Gt, -sigma_v * L), ca.horzcat(-Gt, ca.SX.zeros(n2, n)))
    return ca.Function("error_dynamics_printed",
                       [x_hat, tau, K_tilde, L, sigma_w, sigma_a, sigma_v, theta],
                       [A, G_xi, ca.jacobian(psi, theta)],
                       ["x_hat", "tau", "K_tilde", "L", "sigma_w", "sigma_a", "sigma_v",
                        "theta"],
                       ["A", "G_xi", "psi_theta"])


def mse_step_function(ws, law) -> ca.Function:
    """``mse_step_<law>``: one sample of the noise-free loop and of the covariance of [x; x̂].

    State ``[s; vec Σ]`` (Σ of z = [x; x̂_prior], 4n × 4n); per sample x_d, q̈_d; ``ctrl``,
    ``theta_plant``, ``theta``. Outputs the next state, the sample's E‖ξ‖² split into the
    covariance part Tr(TΣTᵀ) and the mean part ‖ξ̄‖², and the linearisation Φ (of z) and Γ
    (of the noise): by CasADi's Jacobian of the whole sample, or chained through the blocks'
    Jacobians (``GenerateOptions.linearisation``).
    """
    if ws.options.linearisation == "chained":
        return chained_mse_step_function(ws, law)
    return exact_mse_step_function(ws, law)


@kernels.cached
def exact_mse_step_function(ws, law) -> ca.Function:
    """:func:`mse_step_function` by CasADi's Jacobian of the closed-loop step (SX)."""
    n, n2 = ws.n, 2 * ws.n
    step = closed_loop.closed_loop_step_function(ws, law)
    ns = step.size1_in("s")
    s = ca.SX.sym("s", ns)
    Sigma = ca.SX.sym("Sigma", 2 * n2, 2 * n2)
    x_d, qddot_d = ca.SX.sym("x_d", n2), ca.SX.sym("qddot_d", n)
    noise = ca.SX.sym("noise", step.size1_in("v") + step.size1_in("w"))
    ctrl = ca.SX.sym("ctrl", step.size1_in("ctrl"))
    theta_plant = ca.SX.sym("theta_plant", ws.n_theta)
    theta = ca.SX.sym("theta", ws.n_theta)
    v, w = noise[:n], noise[n:]
    s_next, _ = step(s, x_d, qddot_d, v, w, ctrl, theta_plant, theta)
    z, z_next = s[: 2 * n2], s_next[: 2 * n2]            # [x; x̂] lead the loop state
    Phi = ca.substitute(ca.jacobian(z_next, z), noise, ca.DM.zeros(noise.shape))
    Gamma = ca.substitute(ca.jacobian(z_next, noise), noise, ca.DM.zeros(noise.shape))
    s_free = ca.substitute(s_next, noise, ca.DM.zeros(noise.shape))
    T = xi_transform(n2)
    xi_mean = T @ z - ca.vertcat(ca.DM.zeros(n2, 1), x_d)
    cov_part = ca.trace(T @ Sigma @ T.T)
    Sigma_next = Phi @ Sigma @ Phi.T + Gamma @ Gamma.T
    return kernels.function(
        ws, f"mse_step_{law}",
        [ca.vertcat(s, ca.vec(Sigma)), x_d, qddot_d, ctrl, theta_plant, theta],
        [ca.vertcat(s_free, ca.vec((Sigma_next + Sigma_next.T) / 2)), cov_part,
         ca.sumsqr(xi_mean), Phi, Gamma],
        ["state", "x_d", "qddot_d", "ctrl", "theta_plant", "theta"],
        ["state_next", "mse_cov", "mse_mean", "Phi", "Gamma"])


def _symbols(fn):
    """The symbol type a Function's own expressions are in (SX or MX)."""
    return ca.MX if fn.is_a("MXFunction") else ca.SX


@kernels.cached
def mse_step_core_function(ws, law) -> ca.Function:
    """``mse_step_<law>_core``: mse_step without its Φ and Γ outputs, the horizon's base
    (a mapaccum builds every output of its base for every sample: 3.0 s for 10⁴ samples with
    them, 1.25 s without)."""
    step = mse_step_function(ws, law)
    args = [_symbols(step).sym(name, step.sparsity_in(name)) for name in step.name_in()]
    core = CORE_OUTPUTS
    outs = step.call(dict(zip(step.name_in(), args)))
    return ca.Function(f"{step.name()}_core", args, [outs[name] for name in core],
                       step.name_in(), list(core))


def mse_horizon_function(ws, law, horizon=HORIZON) -> ca.Function:
    """``mse_horizon_<law>``: E‖ξ‖² predicted at every sample of a horizon, by ``mapaccum``.

    Inputs: the initial state [s0; vec Σ0], x_d (2n × K), q̈_d (n × K), ctrl, theta_plant,
    theta. Outputs the covariance and mean parts per sample (1 × K each) and the state after
    each sample (the forward sweep of :func:`mse_adjoint_function`).
    """
    step = mse_step_core_function(ws, law)
    args = _per_sample_inputs(step, ("x_d", "qddot_d"), horizon, first="state0")
    out = _chained_mapaccum(step, args, ("x_d", "qddot_d"), horizon)
    return ca.Function(f"mse_horizon_{law}", list(args.values()),
                       [out[k] for k in CORE_OUTPUTS_OF_HORIZON], list(args),
                       list(HORIZON_OUTPUTS))


#: Samples per mapaccum block of the horizons: CasADi builds a mapaccum in time growing faster
#: than its length (Panda's mse step: 1.1 s for 10³ samples, 16.7 s for 10⁴), so a horizon
#: chains blocks of this many.
BLOCK = 1000


def _chained_mapaccum(fn, args, per_sample, horizon) -> dict:
    """``fn`` accumulated over ``horizon`` samples (its first input and output the carry) as
    a chain of ``BLOCK``-sample mapaccums, the same sequence of steps: its outputs by name,
    one column per sample."""
    block = min(BLOCK, horizon)
    if horizon % block:
        raise ValueError(f"a horizon of {horizon} samples is not a multiple of {block}")
    acc = fn.mapaccum(f"{fn.name()}_acc", block)
    names = fn.name_in()
    carry, outs = args[next(iter(args))], []
    for b in range(horizon // block):
        cols = slice(b * block, (b + 1) * block)
        call = {names[0]: carry}
        for name, arg in zip(names[1:], list(args.values())[1:], strict=True):
            call[name] = arg[:, cols] if name in per_sample else arg
        out = acc.call(call)
        carry = out[fn.name_out(0)][:, -1]
        outs.append(out)
    return {name: ca.horzcat(*[o[name] for o in outs]) for name in fn.name_out()}


@kernels.cached
def mse_vjp_function(ws, law) -> ca.Function:
    r"""``mse_vjp_<law>``: one backward sample of the adjoint of J = Σ_k w_k Tr(TΣ_kTᵀ).

    With the carry c = [λ; g_ctrl; g_θ] and λ_{k+1} the adjoint of the state after sample k:

    .. math:: \lambda_k = w_k \partial_s c_k + \lambda_{k+1}^T \partial_s F,\quad
              g \mathrel{+}= w_k \partial_p c_k + \lambda_{k+1}^T \partial_p F

    for p = ctrl and θ_plant; the gradient is the carry after the sweep from k = K−1 to 0.
    """
    step = mse_step_function(ws, law)
    ns, n_ctrl, p = step.size1_in("state"), step.size1_in("ctrl"), step.size1_in("theta_plant")
    X = _symbols(step)
    carry = X.sym("carry", ns + n_ctrl + p)
    state, x_d, qddot_d = X.sym("state", ns), X.sym("x_d", step.size1_in("x_d")), \
        X.sym("qddot_d", step.size1_in("qddot_d"))
    weight, ctrl = X.sym("weight"), X.sym("ctrl", n_ctrl)
    theta_plant, theta = X.sym("theta_plant", p), X.sym("theta", p)
    out = step(state=state, x_d=x_d, qddot_d=qddot_d, ctrl=ctrl, theta_plant=theta_plant,
               theta=theta)
    J = weight * out["mse_cov"] + ca.dot(carry[:ns], out["state_next"])
    wrt = ca.vertcat(state, ctrl, theta_plant)
    carry_next = ca.gradient(J, wrt) + ca.vertcat(ca.DM.zeros(ns), carry[ns:])
    ports = ([carry, state, x_d, qddot_d, weight, ctrl, theta_plant, theta], [carry_next],
             ["carry", "state", "x_d", "qddot_d", "weight", "ctrl", "theta_plant", "theta"],
             ["carry_next"])
    if X is ca.MX:
        return ca.Function(f"mse_vjp_{law}", *ports)
    return kernels.function(ws, f"mse_vjp_{law}", *ports)


def mse_adjoint_function(ws, law, horizon=HORIZON) -> ca.Function:
    """``mse_adjoint_<law>``: the backward sweep of :func:`mse_vjp_function` by ``mapaccum``.

    Its columns run backwards in time: the caller gives the states entering samples
    K−1 … 0 (from ``mse_horizon``'s forward sweep), their references and weights in that
    order, and reads the gradient with respect to ``ctrl`` and ``theta_plant`` from the last
    carry. One forward and one backward sweep replace reverse AD through the 10⁴-sample
    ``mapaccum`` (5.3 MB of C; docs/model.md, "How the generated code is shaped").
    """
    vjp = mse_vjp_function(ws, law)
    return _adjoint_sweep(vjp, f"mse_adjoint_{law}", horizon)


def _adjoint_sweep(vjp, name, horizon) -> ca.Function:
    """The backward sweep of ``vjp`` over ``horizon`` samples: its carry after the last."""
    per_sample = ("state", "x_d", "qddot_d", "weight")
    args = _per_sample_inputs(vjp, per_sample, horizon, first="carry0")
    carry = _chained_mapaccum(vjp, args, per_sample, horizon)["carry_next"]
    return ca.Function(name, list(args.values()), [carry[:, -1]], list(args), ["carry"])


@kernels.cached
def mean_vjp_function(ws, law) -> ca.Function:
    r"""``mse_mean_vjp_<law>``: one backward sample of the adjoint of the mean part,
    J̄ = Σ_k w_k ‖ξ̄_k‖², which depends on the noise-free loop state s only: through the
    closed-loop step, not Φ and Σ (so a fraction of mse_vjp's work). The same carry
    [λ_s; g_ctrl; g_θ] as :func:`mse_vjp_function`; ``state`` is the loop state s."""
    n2 = 2 * ws.n
    step = closed_loop.closed_loop_step_function(ws, law)
    ns, n_ctrl, p = step.size1_in("s"), step.size1_in("ctrl"), ws.n_theta
    carry, s = ca.SX.sym("carry", ns + n_ctrl + p), ca.SX.sym("state", ns)
    x_d, qddot_d, weight = ca.SX.sym("x_d", n2), ca.SX.sym("qddot_d", ws.n), ca.SX.sym("weight")
    ctrl, theta_plant = ca.SX.sym("ctrl", n_ctrl), ca.SX.sym("theta_plant", p)
    theta = ca.SX.sym("theta", p)
    s_next, _ = step(s, x_d, qddot_d, ca.DM.zeros(step.size1_in("v")),
                     ca.DM.zeros(step.size1_in("w")), ctrl, theta_plant, theta)
    xi = xi_transform(n2) @ s[: 2 * n2] - ca.vertcat(ca.DM.zeros(n2, 1), x_d)
    J = weight * ca.sumsqr(xi) + ca.dot(carry[:ns], s_next)
    carry_next = (ca.gradient(J, ca.vertcat(s, ctrl, theta_plant))
                  + ca.vertcat(ca.DM.zeros(ns), carry[ns:]))
    return kernels.function(ws, f"mse_mean_vjp_{law}",
                            [carry, s, x_d, qddot_d, weight, ctrl, theta_plant, theta],
                            [carry_next], ["carry", "state", "x_d", "qddot_d", "weight", "ctrl",
                                           "theta_plant", "theta"], ["carry_next"])


def mean_adjoint_function(ws, law, horizon=HORIZON) -> ca.Function:
    """``mse_mean_adjoint_<law>``: the backward sweep of :func:`mean_vjp_function` (the
    gradient of the mean part; with ``mse_adjoint``'s, of the whole E‖ξ‖²)."""
    return _adjoint_sweep(mean_vjp_function(ws, law), f"mse_mean_adjoint_{law}", horizon)


def _per_sample_inputs(fn, per_sample, horizon, *, first):
    """MX inputs of a mapaccum of ``fn`` over ``horizon`` samples by port name: one column
    per sample for ``per_sample``, shared otherwise; the accumulated first input renamed."""
    args = {first: ca.MX.sym(first, fn.sparsity_in(0))}
    for name in fn.name_in()[1:]:
        args[name] = (ca.MX.sym(name, fn.size1_in(name), horizon) if name in per_sample
                      else ca.MX.sym(name, fn.sparsity_in(name)))
    return args


def steady_state_function(ws, law) -> ca.Function:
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
    n, n2 = ws.n, 2 * ws.n
    step = closed_loop.closed_loop_step_function(ws, law)
    ns, p_count = step.size1_in("s"), ws.n_theta
    n_ctrl = step.size1_in("ctrl")
    z = ca.SX.sym("z", 2 * n2)
    P = ca.SX.sym("P", n2 * n2)
    x_d = ca.SX.sym("x_d", n2)
    ctrl, theta_plant = ca.SX.sym("ctrl", n_ctrl), ca.SX.sym("theta_plant", p_count)
    theta = ca.SX.sym("theta", p_count)
    rest = ca.DM.zeros(ns - 2 * n2 - n2 * n2)          # aux, τ_prev, K_prev (unused at rest)
    state = ca.vertcat(z, P, rest, ca.DM.zeros((2 * n2) ** 2))   # Σ = 0: only F, Φ, Γ used
    # The linearisation is mse_step's (one set of derivative kernels for both).
    out = mse_step_function(ws, law)(state=state, x_d=x_d, qddot_d=ca.DM.zeros(n), ctrl=ctrl,
                                     theta_plant=theta_plant, theta=theta)
    lin = ca.Function("steady_lin", [z, P, x_d, ctrl, theta_plant, theta],
                      [out["state_next"][: 2 * n2], out["Phi"], out["Gamma"]])
    # MX, so that the 64 × 64 solve is one linear-solver node ("qr" is code-generated).
    x = ca.MX.sym("x", p_count + 2 * n2)
    p = ca.MX.sym("p", n2 * n2 + n2 + n_ctrl + p_count)
    thm, zm = x[:p_count], x[p_count:]
    Pm, xdm = p[: n2 * n2], p[n2 * n2: n2 * n2 + n2]
    cm, tm = p[n2 * n2 + n2: n2 * n2 + n2 + n_ctrl], p[n2 * n2 + n2 + n_ctrl:]
    Fz, Phi_m, Gamma_m = lin(zm, Pm, xdm, cm, thm, tm)
    m = (2 * n2) ** 2
    vec_sigma = ca.solve(ca.MX.eye(m) - ca.kron(Phi_m, Phi_m), ca.vec(Gamma_m @ Gamma_m.T), "qr")
    T = xi_transform(n2)
    Sigma = ca.reshape(vec_sigma, 2 * n2, 2 * n2)
    xi = T @ zm - ca.vertcat(ca.DM.zeros(n2, 1), xdm)
    mse = ca.trace(T @ Sigma @ T.T) + ca.sumsqr(xi)
    return ca.Function(f"steady_state_{law}", [x, p], [mse, zm - Fz], ["x", "p"],
                       ["mse", "g"])


def generated(ws, *, sx_only: bool = False) -> dict[str, list]:
    """The ``sensitivity`` group (Chapter 5), for workspaces that ask for it: the printed
    error dynamics and, per law, the mean-square-error step, its horizon and — for fixed
    gains — the steady state and the adjoint sweep (``sx_only``: the SX Functions only)."""
    if not ws.options.sensitivity:
        return {}
    entries, adjoint = [Entry(printed_error_dynamics_function(ws))], []
    chained = ws.options.linearisation == "chained"
    if sx_only and chained:    # its steps, horizons and adjoint sweep are MX
        return {"sensitivity": entries, ADJOINT_GROUP: [Entry(mean_vjp_function(ws, "fixed"))]}
    if sx_only:   # the horizons, the adjoint sweep and the steady state are MX
        return {"sensitivity": entries + [Entry(mse_step_function(ws, law)) for law in LAWS],
                ADJOINT_GROUP: [Entry(mse_vjp_function(ws, "fixed")),
                                Entry(mean_vjp_function(ws, "fixed"))]}
    for law in LAWS:
        entries += [Entry(mse_step_function(ws, law)),
                    mapaccum_entry(mse_step_core_function(ws, law),
                                   mse_horizon_function(ws, law), HORIZON,
                                   outputs=CORE_OUTPUTS_OF_HORIZON)]
        if law == "fixed":
            # The lyapunov law's gain vanishes with the error (f = 0 at rest), so its loop
            # has no stable equilibrium to linearise about: the worst case is for fixed gains.
            # Chained (an arm's): not generated, its (4n)² × (4n)² solve is 784 × 784 for a
            # 7-joint arm; runtime solves the Lyapunov equation of mse_step's Φ, Γ instead.
            if not chained:
                entries.append(Entry(steady_state_function(ws, law)))
            # Compiled only, as the reverse-mode gradient was: the backward step holds second
            # derivatives of the loop (49 k flat instructions, 3.7 MB serialized). A group of
            # its own: most of the C (Panda's: 6 of 7.5 MB), compiled while the predictions
            # run, and the kernels it shares with the steps go to kernels.c.
            adjoint += [Entry(mse_vjp_function(ws, law), fallback=Fallback("none")),
                        Entry(mse_adjoint_function(ws, law), fallback=Fallback("none")),
                        Entry(mean_vjp_function(ws, law), fallback=Fallback("none")),
                        Entry(mean_adjoint_function(ws, law), fallback=Fallback("none"))]
    return {"sensitivity": entries, ADJOINT_GROUP: adjoint}
