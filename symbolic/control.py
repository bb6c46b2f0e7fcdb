"""Computed-torque control (3.32), the baseline laws, and the assembled ``control_step_<law>``.

One control step at sample t_k: correct the observer with z_k, compute the gain, the torque
(saturated at ±τ_max), then propagate the observer to t_{k+1} with that torque (SPEC §4, §5).
Scenario quantities (dt, noise levels, E, ω0, ζ0, …) are one packed input ``ctrl`` whose layout
:func:`control_layout` gives, so a scenario changes them without regeneration.
"""

from __future__ import annotations

import casadi as ca

from symbolic import gain_law, kernels, observer, sde

LAWS = ("thesis", "lyapunov", "fixed", "workbook")
OBSERVERS = ("cd-ekf", "kalman-bucy")

#: Status bits reported by a control step.
STATUS_MEASUREMENT_SKIPPED = 1
STATUS_GAIN_GUARD = 2
STATUS_SATURATED = 4
STATUS_NONFINITE = 8   # observer or torque not finite: torque set to zero


def control_layout(n: int) -> list[tuple[str, int]]:
    """Names and sizes of the entries of the packed ``ctrl`` input, in order."""
    n2 = 2 * n
    return [("dt", 1), ("sigma_w", 1), ("r_var", 1), ("E", 1), ("omega0", 1), ("zeta0", 1),
            ("tau_max", n), ("eps_gain", 1), ("wb_kp", n), ("wb_kd", n), ("lp_omega_c", 1),
            ("lp_zeta_c", 1), ("Q_t", n2 * n2)]


def unpack_ctrl(ctrl, n):
    """Split the packed SX vector into named entries (Q_t reshaped to 2n × 2n)."""
    out, k = {}, 0
    for name, size in control_layout(n):
        out[name] = ctrl[k:k + size]
        k += size
    out["Q_t"] = ca.reshape(out["Q_t"], 2 * n, 2 * n)
    return out


def ctc_torque(model, x_hat, x_d, qddot_d, K, theta):
    """Computed torque, eq. (3.32), with K = [Kp Kd] acting on f = x_d − x̂.

    .. math:: \\tau = M(\\hat q)(\\ddot q_d + K_d(\\dot q_d - \\hat{\\dot q})
              + K_p(q_d - \\hat q)) + N(\\hat q, \\hat{\\dot q})
    """
    n = model.n
    q, qdot = x_hat[:n], x_hat[n:]
    M = model.casadi_function("M")(q, theta)
    N = model.casadi_function("N")(q, qdot, theta)
    return M @ (qddot_d + K @ (x_d - x_hat)) + N                     # Eq. (3.32)


def pd_gravity_torque(model, x_hat, x_d, K, theta):
    """Workbook independent-joint PD in torque units plus model gravity compensation."""
    n = model.n
    gravity = model.casadi_function("N")(x_hat[:n], ca.SX.zeros(n), theta)  # N(q, 0) = ∂V/∂q
    return K @ (x_d - x_hat) + gravity


def saturate(tau, tau_max):
    """Clip element-wise at ±τ_max (one bound per joint); also return 1 if any entry was
    clipped."""
    clipped = ca.fmin(ca.fmax(tau, -tau_max), tau_max)
    hit = 0
    for k in range(tau.shape[0]):
        hit = ca.logic_or(hit, ca.fabs(tau[k]) > tau_max[k])
    return clipped, hit


def law_gain(law, model, x_post, x_d, tau_prev, K_prev, p, theta):
    """The n × 2n gain [Kp Kd] of a law, and 1 if its guard kept the previous gain."""
    n = model.n
    I = ca.SX.eye(n)
    if law == "fixed":
        return ca.horzcat(p["omega0"] ** 2 * I, 2 * p["zeta0"] * p["omega0"] * I), 0
    if law == "workbook":
        return ca.horzcat(ca.diag(p["wb_kp"]), ca.diag(p["wb_kd"])), 0
    if law == "thesis":
        W = sde.drift_jacobian(model, x_post, tau_prev, theta)       # at x̂ and τ_{k−1}
    elif law == "lyapunov":
        W = gain_law.lyapunov_S(n, p["omega0"], p["zeta0"])
    else:
        raise ValueError(f"unknown law {law!r}; use one of {LAWS}")
    K_tilde_prev = ca.vertcat(ca.SX.zeros(n, 2 * n), K_prev)
    K_tilde, guarded = gain_law.energy_gain_function(model)(
        W, x_d - x_post, p["E"], p["Q_t"], K_tilde_prev, p["eps_gain"])
    return K_tilde[n:, :], guarded                                   # K_t = lower rows of K̃


def control_step_expr(law, model, *, observer_kind="cd-ekf"):
    """Symbols and outputs of one control step (see :func:`control_step_function`)."""
    n, n2 = model.n, 2 * model.n
    sym = {
        "z": ca.SX.sym("z", n), "x_hat": ca.SX.sym("x_hat", n2), "P": ca.SX.sym("P", n2, n2),
        "aux": ca.SX.sym("aux", n2), "x_d": ca.SX.sym("x_d", n2),
        "qddot_d": ca.SX.sym("qddot_d", n), "tau_prev": ca.SX.sym("tau_prev", n),
        "K_prev": ca.SX.sym("K_prev", n, n2), "ctrl": ca.SX.sym("ctrl", _ctrl_size(n)),
        "theta": ca.SX.sym("theta", len(model.param_names)),
    }
    p = unpack_ctrl(sym["ctrl"], n)
    z, x_hat, P, aux, theta = sym["z"], sym["x_hat"], sym["P"], sym["aux"], sym["theta"]
    if law == "workbook":
        x_post, aux_next, skipped = observer.lowpass_correct_function(model)(
            z, x_hat, aux, p["dt"], p["lp_omega_c"], p["lp_zeta_c"])
        P_post = P
    elif observer_kind == "cd-ekf":
        x_post, P_post, skipped = observer.ekf_correct_function(model)(z, x_hat, P, p["r_var"])
        aux_next = aux
    else:  # Kalman–Bucy: the measurement enters over the coming sample
        x_post, P_post, aux_next = x_hat, P, aux
        skipped = 1 - observer.measurement_is_finite(z)
    K, guarded = law_gain(law, model, x_post, sym["x_d"], sym["tau_prev"], sym["K_prev"], p,
                          theta)
    if law == "workbook":
        tau_raw = pd_gravity_torque(model, x_post, sym["x_d"], K, theta)
    else:
        tau_raw = ctc_function(model)(x_post, sym["x_d"], sym["qddot_d"], K[:, :n], K[:, n:],
                                      theta)
    tau_ok = observer.all_finite(tau_raw)
    # A non-finite torque (e.g. a diverged observer) is never sent: zero it and say so,
    # rather than let fmin/fmax turn NaN into ±τ_max.
    tau, saturated = saturate(ca.if_else(tau_ok, tau_raw, ca.SX.zeros(model.n)), p["tau_max"])
    if law == "workbook":
        x_next, P_next = x_post, P_post
    elif observer_kind == "cd-ekf":
        x_next, P_next = observer.ekf_propagate_function(model, model.ekf_phi)(
            x_post, P_post, tau, p["dt"], p["sigma_w"], theta)
    else:
        x_next, P_next, _ = observer.kalman_bucy_propagate_function(model)(
            z, x_post, P_post, tau, p["dt"], p["sigma_w"], p["r_var"], theta)
    nonfinite = 1 - ca.logic_and(tau_ok, observer.all_finite(ca.vertcat(x_next,
                                                                          ca.vec(P_next))))
    status = (STATUS_MEASUREMENT_SKIPPED * skipped + STATUS_GAIN_GUARD * guarded
              + STATUS_SATURATED * saturated + STATUS_NONFINITE * nonfinite)
    outputs = {"x_post": x_post, "x_next": x_next, "P_next": P_next, "aux_next": aux_next,
               "tau": tau, "Kp": K[:, :n], "Kd": K[:, n:], "status": status}
    return sym, outputs


def _ctrl_size(n):
    return sum(size for _, size in control_layout(n))


def function_suffix(law, observer_kind):
    """``thesis``, ``lyapunov_kb`` …: the law, plus ``_kb`` for the Kalman–Bucy observer."""
    return law + ("_kb" if observer_kind == "kalman-bucy" and law != "workbook" else "")


@kernels.cached
def control_step_function(law, model, *, observer_kind="cd-ekf") -> ca.Function:
    """``control_step_<law>``: measurement, observer state, reference, previous torque and
    gain, packed scenario parameters, θ → estimate at t_k, observer state for t_{k+1},
    torque, Kp, Kd, status."""
    sym, out = control_step_expr(law, model, observer_kind=observer_kind)
    in_names = list(sym)
    out_names = list(out)
    return kernels.function(f"control_step_{function_suffix(law, observer_kind)}",
                            [sym[k] for k in in_names], [out[k] for k in out_names],
                            in_names, out_names)


@kernels.cached
def ctc_function(model) -> ca.Function:
    """``ctc_torque(x_hat, x_d, qddot_d, Kp, Kd, theta) -> tau`` (eq. 3.32, unsaturated)."""
    n, n2 = model.n, 2 * model.n
    x_hat, x_d, qddot_d = ca.SX.sym("x_hat", n2), ca.SX.sym("x_d", n2), ca.SX.sym("qddot_d", n)
    Kp, Kd = ca.SX.sym("Kp", n, n), ca.SX.sym("Kd", n, n)
    theta = ca.SX.sym("theta", len(model.param_names))
    tau = ctc_torque(model, x_hat, x_d, qddot_d, ca.horzcat(Kp, Kd), theta)
    return kernels.function("ctc_torque", [x_hat, x_d, qddot_d, Kp, Kd, theta], [tau],
                            ["x_hat", "x_d", "qddot_d", "Kp", "Kd", "theta"], ["tau"])


#: The (law, observer) pairs generated. The Kalman–Bucy observer unrolls its RK4 substeps
#: (2.5 MB of C per law for the planar arm), so only the lyapunov law gets it, and only for
#: models that ask for it (``RobotModel.observers``).
GENERATED_LOOPS = (("thesis", "cd-ekf"), ("lyapunov", "cd-ekf"), ("fixed", "cd-ekf"),
                   ("workbook", "cd-ekf"), ("lyapunov", "kalman-bucy"))


def generated_loops(model):
    """The (law, observer) pairs generated for ``model``."""
    return tuple((law, kind) for law, kind in GENERATED_LOOPS if kind in model.observers)
