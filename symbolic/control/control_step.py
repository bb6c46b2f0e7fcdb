"""One control step ``control_step_<law>`` assembled from an observer and a law (their specs).

At sample t_k: correct the observer with z_k, compute the gain, the torque (saturated at
±τ_max), then propagate the observer to t_{k+1} with that torque. Scenario quantities (dt,
noise levels, E, ω0, ζ0, …) are one packed input ``ctrl`` whose layout :func:`control_layout`
gives (the registry's keys), so a scenario changes them without regeneration.
"""

from __future__ import annotations

import casadi as ca

from itogen.symbolic import kernels
from itogen.symbolic.control.loop_specs import CtrlKey, CtrlShape, StepSymbols
from itogen.symbolic.stochastic.observers.common import all_finite

#: Status bits reported by a control step.
STATUS_MEASUREMENT_SKIPPED = 1
STATUS_GAIN_GUARD = 2
STATUS_SATURATED = 4
STATUS_NONFINITE = 8   # observer or torque not finite: torque set to zero

#: The ``ctrl`` keys of the loop itself: the sample time, the plant's noise, the torque bound.
LOOP_KEYS = (
    CtrlKey("dt", CtrlShape.SCALAR, "s", "sample time Δ", scenario="dt", rule="positive"),
    CtrlKey("sigma_w", CtrlShape.JOINT_MATRIX, "N·m·s^½",
            "process-noise intensity σ_w: the torque noise Σ_w dB (σ_w I in the thesis)",
            scenario="sigma_w", rule="nonnegative", broadcast=True),
    CtrlKey("r_var", CtrlShape.SCALAR, "rad²", "measurement-noise variance σ_v²",
            scenario="r_var", rule="positive"),
    CtrlKey("tau_max", CtrlShape.JOINTS, "N·m", "torque bound, per joint",
            scenario="tau_max", rule="positive", broadcast=True),
    CtrlKey("sigma_a", CtrlShape.SCALAR, "rad·s^-1.5",
            "acceleration-noise intensity σ_a: σ_a dB on every joint's q̈, whatever its inertia",
            scenario="sigma_a", rule="nonnegative", default=0.0),
)
#: The packed order of the ``ctrl`` of manifest format 2 (generated code and C callers rely on
#: it); keys of observers and laws registered later follow.
CTRL_ORDER = ("dt", "sigma_w", "r_var", "E", "omega0", "zeta0", "tau_max", "eps_gain", "wb_kp",
              "wb_kd", "lp_omega_c", "lp_zeta_c", "Q_t")


def control_layout(ws) -> list[tuple[str, int]]:
    """Names and sizes of the entries of the packed ``ctrl`` input, in order."""
    return [(key.name, key.shape.size(ws.n)) for key in ws.registry.ctrl_keys()]


def unpack_ctrl(ws, ctrl) -> dict:
    """Split the packed SX vector into named entries (2n × 2n ones reshaped)."""
    out, k = {}, 0
    for key in ws.registry.ctrl_keys():
        size = key.shape.size(ws.n)
        out[key.name] = ctrl[k:k + size]
        if key.shape is CtrlShape.STATE_MATRIX:
            out[key.name] = ca.reshape(out[key.name], 2 * ws.n, 2 * ws.n)
        elif key.shape is CtrlShape.JOINT_MATRIX:
            out[key.name] = ca.reshape(out[key.name], ws.n, ws.n)
        k += size
    return out


def ctrl_size(ws) -> int:
    return sum(size for _, size in control_layout(ws))


def saturate(tau, tau_max):
    """Clip element-wise at ±τ_max (one bound per joint); also return 1 if any entry was
    clipped."""
    clipped = ca.fmin(ca.fmax(tau, -tau_max), tau_max)
    hit = 0
    for k in range(tau.shape[0]):
        hit = ca.logic_or(hit, ca.fabs(tau[k]) > tau_max[k])
    return clipped, hit


def step_symbols(ws) -> dict[str, ca.SX]:
    """The inputs of a control step by port name, in port order."""
    n, n2 = ws.n, 2 * ws.n
    return {
        "z": ca.SX.sym("z", n), "x_hat": ca.SX.sym("x_hat", n2), "P": ca.SX.sym("P", n2, n2),
        "aux": ca.SX.sym("aux", n2), "x_d": ca.SX.sym("x_d", n2),
        "qddot_d": ca.SX.sym("qddot_d", n), "tau_prev": ca.SX.sym("tau_prev", n),
        "K_prev": ca.SX.sym("K_prev", n, n2), "ctrl": ca.SX.sym("ctrl", ctrl_size(ws)),
        "theta": ca.SX.sym("theta", ws.n_theta),
    }


def control_step_expr(ws, law, obs):
    """Symbols and outputs of one control step of ``law`` with ``obs`` (their specs)."""
    sym = step_symbols(ws)
    p = unpack_ctrl(ws, sym["ctrl"])
    step = StepSymbols(**{k: v for k, v in sym.items() if k != "ctrl"}, p=p)
    x_post, P_post, aux_next, skipped = obs.correct(ws, step)
    K, guarded = law.gain(ws, step, x_post)
    tau_raw = law.torque(ws, step, x_post, K)
    tau_ok = all_finite(tau_raw)
    # A non-finite torque (e.g. a diverged observer) is never sent: zero it and say so,
    # rather than let fmin/fmax turn NaN into ±τ_max.
    tau, saturated = saturate(ca.if_else(tau_ok, tau_raw, ca.SX.zeros(ws.n)), p["tau_max"])
    x_next, P_next = obs.propagate(ws, step, x_post, P_post, tau)
    nonfinite = 1 - ca.logic_and(tau_ok, all_finite(ca.vertcat(x_next, ca.vec(P_next))))
    status = (STATUS_MEASUREMENT_SKIPPED * skipped + STATUS_GAIN_GUARD * guarded
              + STATUS_SATURATED * saturated + STATUS_NONFINITE * nonfinite)
    outputs = {"x_post": x_post, "x_next": x_next, "P_next": P_next, "aux_next": aux_next,
               "tau": tau, "Kp": K[:, :ws.n], "Kd": K[:, ws.n:], "status": status}
    return sym, outputs


def control_step_function(ws, law: str, observer: str | None = None) -> ca.Function:
    """``control_step_<law>``: measurement, observer state, reference, previous torque and
    gain, packed scenario parameters, θ → estimate at t_k, observer state for t_{k+1},
    torque, Kp, Kd, status. ``observer``: by name (default: the registry's; a law that fixes
    its own ignores it)."""
    law, obs = ws.registry.resolve(law, observer)
    suffix = ws.registry.loop_suffix(law, obs)

    def build():
        sym, out = control_step_expr(ws, law, obs)
        return kernels.function(ws, f"control_step_{suffix}", list(sym.values()),
                                list(out.values()), list(sym), list(out))

    return ws.cached(("control_step", suffix), build)
