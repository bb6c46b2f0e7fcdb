"""One closed-loop sample (plant, measurement, control step) and its ``mapaccum`` (SPEC §5).

The loop state is ``s = [x; x_hat; vec P; aux; tau_prev; vec K_prev]``. Per sample the inputs
are the reference (x_d, qddot_d at t_k) and standard-normal noise: ``v`` (n) for the encoders,
``w`` (n × n_sub) for the Euler–Maruyama substeps of the plant (eq. 3.1, SPEC §2). Noise is an
input because CasADi has no random generator; numpy draws it from a seed.
"""

from __future__ import annotations

import casadi as ca

from symbolic import control, kernels

#: Euler–Maruyama substeps per control sample (SPEC §2).
N_SUB = 10
#: Samples per generated ``closed_loop_sim`` call; longer horizons chain calls.
CHUNK = 1000


def state_layout(n: int) -> list[tuple[str, int]]:
    """Names and sizes of the loop state's entries."""
    n2 = 2 * n
    return [("x", n2), ("x_hat", n2), ("P", n2 * n2), ("aux", n2), ("tau_prev", n),
            ("K_prev", n * n2)]


def output_layout(n: int) -> list[tuple[str, int]]:
    """Names and sizes of the per-sample output column of ``closed_loop_sim``."""
    n2 = 2 * n
    return [("x", n2), ("x_post", n2), ("tau", n), ("Kp", n * n), ("Kd", n * n),
            ("status", 1)]


def _split(vec, layout):
    out, k = {}, 0
    for name, size in layout:
        out[name] = vec[k:k + size]
        k += size
    return out


def plant_step(model, x, tau, w, dt, sigma_w, theta, n_sub=N_SUB):
    """Euler–Maruyama over one sample, τ held: x ← x + h psi + G̃ √h ξ (eqs. 3.1, 3.3)."""
    substep = plant_substep_function(model)
    h = dt / n_sub
    for j in range(n_sub):
        x = substep(x, tau, w[:, j], h, sigma_w, theta)
    return x


@kernels.cached
def plant_substep_function(model) -> ca.Function:
    r"""``plant_substep(x, tau, w, h, sigma_w, theta) -> x_next``: one Euler–Maruyama substep
    of length h [s] with standard-normal w (eq. 3.1):

    .. math:: x + h\,\psi(x, \tau) + \tilde G(q)\sqrt h\,w
              = x + h\,\psi(x, \tau + \sigma_w w / \sqrt h)

    since G̃ = [0; σ_w M⁻¹] is psi's own M⁻¹ on the torque: one forward-dynamics call, no
    separate M⁻¹ (half the plant's cost for a 7-joint arm).
    """
    n, n2 = model.n, 2 * model.n
    x, tau, w = ca.SX.sym("x", n2), ca.SX.sym("tau", n), ca.SX.sym("w", n)
    h, sigma_w = ca.SX.sym("h"), ca.SX.sym("sigma_w")
    theta = ca.SX.sym("theta", len(model.param_names))
    x_next = x + h * model.casadi_function("psi")(x, tau + sigma_w * w / ca.sqrt(h), theta)
    return kernels.function("plant_substep", [x, tau, w, h, sigma_w, theta], [x_next],
                            ["x", "tau", "w", "h", "sigma_w", "theta"], ["x_next"])


@kernels.cached
def closed_loop_step_function(law, model, *, observer_kind="cd-ekf", n_sub=N_SUB):
    """``closed_loop_step_<law>(s, x_d, qddot_d, v, w, ctrl, theta_plant, theta) -> (s_next, y)``.

    ``theta_plant`` drives the simulated robot, ``theta`` the observer and controller (the
    model the controller believes): equal for nominal runs, different for robustness (§6).
    """
    n, n2 = model.n, 2 * model.n
    s = ca.SX.sym("s", sum(size for _, size in state_layout(n)))
    x_d, qddot_d = ca.SX.sym("x_d", n2), ca.SX.sym("qddot_d", n)
    v, w = ca.SX.sym("v", n), ca.SX.sym("w", n, n_sub)
    step = control.control_step_function(law, model, observer_kind=observer_kind)
    ctrl = ca.SX.sym("ctrl", step.sparsity_in("ctrl").shape[0])
    theta = ca.SX.sym("theta", len(model.param_names))
    theta_plant = ca.SX.sym("theta_plant", len(model.param_names))
    p = control.unpack_ctrl(ctrl, n)
    st = _split(s, state_layout(n))
    z = st["x"][:n] + ca.sqrt(p["r_var"]) * v                    # z_k = q(t_k) + v_k
    out = step(z=z, x_hat=st["x_hat"], P=ca.reshape(st["P"], n2, n2), aux=st["aux"], x_d=x_d,
               qddot_d=qddot_d, tau_prev=st["tau_prev"],
               K_prev=ca.reshape(st["K_prev"], n, n2), ctrl=ctrl, theta=theta)
    x_next = plant_step(model, st["x"], out["tau"], w, p["dt"], p["sigma_w"], theta_plant, n_sub)
    K = ca.horzcat(out["Kp"], out["Kd"])
    s_next = ca.vertcat(x_next, out["x_next"], ca.vec(out["P_next"]), out["aux_next"],
                        out["tau"], ca.vec(K))
    y = ca.vertcat(st["x"], out["x_post"], out["tau"], ca.vec(out["Kp"]), ca.vec(out["Kd"]),
                   out["status"])
    suffix = control.function_suffix(law, observer_kind)
    return kernels.function(f"closed_loop_step_{suffix}",
                            [s, x_d, qddot_d, v, ca.vec(w), ctrl, theta_plant, theta],
                            [s_next, y],
                            ["s", "x_d", "qddot_d", "v", "w", "ctrl", "theta_plant", "theta"],
                            ["s_next", "y"])


def closed_loop_sim_function(law, model, *, observer_kind="cd-ekf", n_sub=N_SUB, chunk=CHUNK):
    """``closed_loop_sim_<law>``: ``chunk`` samples by one ``mapaccum`` of the closed-loop step.

    Inputs: s0, x_d (2n × chunk), qddot_d (n × chunk), v (n × chunk), w (n·n_sub × chunk),
    ctrl, theta_plant, theta. Outputs: the state after each sample (its last column continues
    the run) and the per-sample outputs y (:func:`output_layout`).
    """
    step = closed_loop_step_function(law, model, observer_kind=observer_kind, n_sub=n_sub)
    sim = step.mapaccum("sim", chunk)
    s0 = ca.MX.sym("s0", step.sparsity_in(0))
    args = [ca.MX.sym(step.name_in(i), step.size1_in(i), chunk) for i in range(1, 5)]
    ctrl = ca.MX.sym("ctrl", step.sparsity_in(5))
    theta_plant = ca.MX.sym("theta_plant", step.sparsity_in(6))
    theta = ca.MX.sym("theta", step.sparsity_in(7))
    s_all, y = sim(s0, *args, ctrl, theta_plant, theta)  # ctrl, θ broadcast over the chunk
    suffix = control.function_suffix(law, observer_kind)
    return ca.Function(f"closed_loop_sim_{suffix}", [s0, *args, ctrl, theta_plant, theta],
                       [s_all, y], ["s0", "x_d", "qddot_d", "v", "w", "ctrl", "theta_plant",
                                    "theta"], ["s", "y"])
