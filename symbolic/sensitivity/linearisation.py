"""The chained linearisation of one closed-loop sample (thesis Ch. 5 for a URDF arm): Φ and Γ
of z = [x; x̂] by the chain rule through each block's Jacobian kernel, and the mean-square-error
step built on them (``GenerateOptions(linearisation="chained")``; the Phantom's is CasADi's
Jacobian of the whole sample, :mod:`symbolic.sensitivity.error_dynamics`)."""

from __future__ import annotations

import casadi as ca

from itogen.symbolic import kernels
from itogen.symbolic.control import closed_loop, control_step
from itogen.symbolic.control.closed_loop import CTRL
from itogen.symbolic.control.loop_specs import StepSymbols
from itogen.symbolic.kernels import GAIN, JOINTS, STATE, THETA, kernel
from itogen.symbolic.stochastic import sde
from itogen.symbolic.stochastic.observers.cd_ekf import ekf_linearisation
from itogen.symbolic.stochastic.observers.common import measurement_matrix


def xi_transform(n2):
    """T with ξ = T [x; x̂] − [0; x_d]: e = x − x̂, k = x − x_d."""
    I, Z = ca.DM.eye(n2), ca.DM.zeros(n2, n2)
    return ca.vertcat(ca.horzcat(I, -I), ca.horzcat(I, Z))


def _torque_lin_name(ws, *, law):
    return f"torque_lin_{law}"


@kernel("dtau", name=_torque_lin_name)
def torque_lin(ws, x_post: STATE, x_d: STATE, qddot_d: JOINTS, tau_prev: JOINTS, K_prev: GAIN,
               ctrl: CTRL, theta: THETA, *, law):
    r"""∂τ/∂x̂⁺ (n × 2n) of a computed-torque law's saturated torque (3.32) at the estimate x̂⁺,
    τ = (M + ΔD)u + N with u = q̈_d + K(x_d − x̂⁺) (the lyapunov law's K depends on f):

    .. math:: \partial\tau/\partial\hat x = \partial_x(Mu + N) + \Delta\,\partial_x(Du)
              + (M + \Delta D)\,\partial u/\partial\hat x

    the first term by :func:`~symbolic.stochastic.sde.inverse_dynamics_jacobian`, ∂u/∂x̂ from the
    law's gain expression."""
    spec, _ = ws.registry.resolve(law, None)
    n, flat = ws.n, ws.flat_view()
    p = control_step.unpack_ctrl(ws, ctrl)
    step = StepSymbols(z=ca.SX.zeros(n), x_hat=x_post, P=ca.SX.zeros(2 * n, 2 * n),
                       aux=ca.SX.zeros(2 * n), x_d=x_d, qddot_d=qddot_d, tau_prev=tau_prev,
                       K_prev=K_prev, theta=theta, p=p)
    K, _ = spec.gain(flat, step, x_post)
    u = qddot_d + K @ (x_d - x_post)
    ID_x, M = sde.inverse_dynamics_jacobian(ws, x_post, u, theta)
    D = ws.function("friction_jac")(x_post[:n], x_post[n:], theta)
    M_s = M if D.nnz() == 0 else M + p["dt"] * D
    dtau = ID_x + p["dt"] * sde.friction_rate(ws, x_post, u, theta) + M_s @ ca.jacobian(u, x_post)
    tau = M_s @ u + ws.function("N")(x_post[:n], x_post[n:], theta)
    inside = ca.vertcat(*[ca.fabs(tau[i]) <= p["tau_max"][i] for i in range(n)])
    return ca.diag(inside) @ dtau              # a saturated joint's torque does not move


@kernels.cached
def chained_mse_step_function(ws, law) -> ca.Function:
    r""":func:`mse_step_function` by the chain rule through the sample's blocks (MX).

    With z = [x; x̂] and the noise [v; w], the blocks and their Jacobians:

    * the EKF's update x̂⁺ = x̂ + L(q + √r v − Hx̂): ∂x̂⁺/∂[x; x̂] = [LH, I − LH], ∂x̂⁺/∂v = √r L;
    * the torque τ(x̂⁺) (:func:`torque_lin`): D_τ = ∂τ/∂x̂⁺;
    * the prediction x̂_{k+1}(x̂⁺, τ): Φ_o, Γ_o with psi_jac held at x̂⁺
      (:func:`~symbolic.stochastic.observers.cd_ekf.ekf_linearisation`);
    * the plant's substeps x_{j+1}(x_j, τ, w_j)
      (:func:`~symbolic.control.closed_loop.plant_substep_lin`), chained backwards: R_j =
      A_{J−1}⋯A_{j+1}, ∂x_{k+1}/∂x = R_{−1}, ∂x_{k+1}/∂τ = Σ_j R_j B_j, ∂x_{k+1}/∂w_j = R_j B_{w,j}.

    The plant's rows of Φ and Γ are its exact derivatives; the observer's differ from them by
    the O(Δ²) terms of ∂psi_jac/∂x̂⁺ in its prediction. Each block is one kernel call a sample
    (not one per direction), and the matrix products are MX (loops in the C, not 10⁵ unrolled
    scalar operations): for a 7-joint arm, Φ is 28 × 28 and Γ 28 × 77.
    """
    n, n2 = ws.n, 2 * ws.n
    step = closed_loop.closed_loop_step_function(ws, law)
    ns, nv, nw = step.size1_in("s"), step.size1_in("v"), step.size1_in("w")
    n_sub = nw // n
    state = ca.MX.sym("state", ns + (2 * n2) ** 2)
    x_d, qddot_d = ca.MX.sym("x_d", n2), ca.MX.sym("qddot_d", n)
    ctrl = ca.MX.sym("ctrl", step.size1_in("ctrl"))
    theta_plant, theta = ca.MX.sym("theta_plant", ws.n_theta), ca.MX.sym("theta", ws.n_theta)
    s, Sigma = state[:ns], ca.reshape(state[ns:], 2 * n2, 2 * n2)
    s_free, y = step(s, x_d, qddot_d, ca.MX.zeros(nv), ca.MX.zeros(nw), ctrl, theta_plant, theta)
    st = closed_loop._split(s, closed_loop.state_layout(n))
    out = closed_loop._split(y, closed_loop.output_layout(n))
    p = control_step.unpack_ctrl(ws, ctrl)
    x_post, tau = out["x_post"], out["tau"]
    D_tau = torque_lin(ws, law=law)(x_post, x_d, qddot_d, st["tau_prev"],
                                    ca.reshape(st["K_prev"], n, n2), ctrl, theta)
    L, Phi_o, Gamma_o = ekf_linearisation(ws)(x_post, ca.reshape(st["P"], n2, n2), tau,
                                              p["dt"], p["r_var"], theta)
    H = ca.DM(measurement_matrix(n))
    D_post = ca.horzcat(L @ H, ca.DM.eye(n2) - L @ H)          # ∂x̂⁺/∂z
    D_obs = Phi_o + Gamma_o @ D_tau                              # ∂x̂_{k+1}/∂x̂⁺, τ(x̂⁺)
    lin = closed_loop.plant_substep_lin(ws)
    h = p["dt"] / n_sub
    x, substeps = st["x"], []
    for _ in range(n_sub):
        x, a_x, a_tau, a_w = lin(x, tau, h, p["sigma_w"], p["sigma_a"], theta_plant)
        substeps.append((a_x, a_tau, a_w))
    # Backwards, R = ∂x_{k+1}/∂x_j; with A_j = I + h[[0, I], a_x] and B_j = h[0; a_τ] only R's
    # velocity columns R_v multiply: R A_j = R + h[R_v a_q, R_q + R_v a_v] (half a 2n × 2n
    # product), R B_j = h R_v a_τ.
    R, U, W = ca.MX.eye(n2), ca.MX(n2, n), [None] * n_sub
    for j in range(n_sub - 1, -1, -1):
        a_x, a_tau, a_w = substeps[j]
        R_v = h * R[:, n:]
        W[j] = R_v @ a_w
        U = U + R_v @ a_tau
        R = R + ca.horzcat(ca.MX(n2, n), h * R[:, :n]) + R_v @ a_x
    Phi = ca.vertcat(ca.horzcat(R, ca.MX(n2, n2)) + U @ (D_tau @ D_post), D_obs @ D_post)
    G_v = ca.sqrt(p["r_var"]) * ca.vertcat(U @ (D_tau @ L), D_obs @ L)
    G_w = ca.horzcat(*W)                         # the plant noise moves x only: Γ = [G_v, [G_w; 0]]
    Gamma = ca.horzcat(G_v, ca.vertcat(G_w, ca.MX(n2, nw)))
    T = ca.DM(xi_transform(n2))
    z = s[: 2 * n2]
    xi_mean = T @ z - ca.vertcat(ca.MX(n2, 1), x_d)
    cov_part = ca.dot(ca.DM(T.T @ T), Sigma)                    # Tr(TΣTᵀ) = ⟨TᵀT, Σ⟩
    # ΓΓᵀ by its blocks (28 × 7 × 28 and 14 × 70 × 14 products for a 7-joint arm, not
    # 28 × 77 × 28)
    noise = G_v @ G_v.T + ca.diagcat(G_w @ G_w.T, ca.MX(n2, n2))
    Sigma_next = Phi @ (Sigma @ Phi.T) + noise
    return ca.Function(
        f"mse_step_{law}", [state, x_d, qddot_d, ctrl, theta_plant, theta],
        [ca.vertcat(s_free, ca.vec((Sigma_next + Sigma_next.T) / 2)),
         cov_part, ca.sumsqr(xi_mean), Phi, Gamma],
        ["state", "x_d", "qddot_d", "ctrl", "theta_plant", "theta"],
        ["state_next", "mse_cov", "mse_mean", "Phi", "Gamma"])
