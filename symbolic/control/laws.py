"""The feedback laws of the control loop: computed torque (3.32) with the thesis's energy gain
(3.30), its Lyapunov variant and fixed gains, and the workbook's independent-joint PD.

Each law is a :class:`~symbolic.control.loop_specs.LawSpec`, registered in
:mod:`symbolic.control.registry`; the gain math is :mod:`symbolic.control.energy_gain`.
"""

from __future__ import annotations

import casadi as ca

from itogen.symbolic.control import energy_gain
from itogen.symbolic.control.loop_specs import IDENTITY, CtrlKey, CtrlShape, LawSpec
from itogen.symbolic.kernels import JOINT_MATRIX, JOINTS, SCALAR, STATE, THETA, kernel
from itogen.symbolic.stochastic import sde

ONE = CtrlShape.SCALAR
OMEGA0 = CtrlKey("omega0", ONE, "rad/s", "natural frequency ω0 of the nominal error dynamics",
                 scenario="gain.omega0", rule="positive")
ZETA0 = CtrlKey("zeta0", ONE, "", "damping ratio ζ0 of the nominal error dynamics",
                scenario="gain.zeta0", rule="positive")
ENERGY = CtrlKey("E", ONE, "", "gain energy Tr(K̃ Q_t K̃ᵀ) of (3.24), or \"matched\"",
                 scenario="gain.E", rule="energy")
EPS_GAIN = CtrlKey("eps_gain", ONE, "", "guard on the two quadratic forms of (3.30)",
                   scenario="gain.eps_gain", rule="positive", default=energy_gain.EPS_GAIN)
Q_T = CtrlKey("Q_t", CtrlShape.STATE_MATRIX, "", "weight Q_t of the energy constraint (3.24)",
              default=IDENTITY)
WB_KP = CtrlKey("wb_kp", CtrlShape.JOINTS, "N·m/rad", "the workbook's proportional gains",
                scenario="workbook.kp")
WB_KD = CtrlKey("wb_kd", CtrlShape.JOINTS, "N·m·s/rad", "the workbook's derivative gains",
                scenario="workbook.kd")


def ctc_torque_expr(ws, x_hat, x_d, qddot_d, K, dt, theta):
    """Computed torque, eq. (3.32), with K = [Kp Kd] acting on f = x_d − x̂, for a torque held
    over the sample Δ:

    .. math:: \\tau = (M + \\Delta D)(\\hat q)(\\ddot q_d + K_d(\\dot q_d - \\hat{\\dot q})
              + K_p(q_d - \\hat q)) + N(\\hat q, \\hat{\\dot q})

    Departs from (3.32) where the model has friction (D = ∂N_f/∂q̇ ≠ 0): a joint whose
    velocity settles within the sample (M⁻¹DΔ ≫ 1, a URDF's damped wrist) changes its velocity
    by Δ(M + ΔD)⁻¹(τ − N) over it, not by ΔM⁻¹(τ − N), so (3.32)'s M would give it 1/(M⁻¹DΔ)
    of the commanded acceleration. M + ΔD inverts that step (the plant's own drift-implicit
    one); it is M without friction, so the thesis's law is unchanged there.
    """
    n = ws.n
    q, qdot = x_hat[:n], x_hat[n:]
    M = ws.function("M")(q, theta)
    D = ws.function("friction_jac")(q, qdot, theta)
    M_sample = M if D.nnz() == 0 else M + dt * D
    N = ws.function("N")(q, qdot, theta)
    return M_sample @ (qddot_d + K @ (x_d - x_hat)) + N              # Eq. (3.32)


@kernel("tau")
def ctc_torque(ws, x_hat: STATE, x_d: STATE, qddot_d: JOINTS, Kp: JOINT_MATRIX,
               Kd: JOINT_MATRIX, dt: SCALAR, theta: THETA):
    """Eq. (3.32), unsaturated (:func:`ctc_torque_expr`)."""
    return ctc_torque_expr(ws, x_hat, x_d, qddot_d, ca.horzcat(Kp, Kd), dt, theta)


def pd_gravity_torque(ws, x_hat, x_d, K, theta):
    """Workbook independent-joint PD in torque units plus model gravity compensation."""
    gravity = ws.function("N")(x_hat[:ws.n], ca.SX.zeros(ws.n), theta)  # N(q, 0) = ∂V/∂q
    return K @ (x_d - x_hat) + gravity


def _ctc(ws, step, x_post, K):
    n = ws.n
    return ctc_torque(ws)(x_post, step.x_d, step.qddot_d, K[:, :n], K[:, n:], step.p["dt"],
                          step.theta)


def _energy_gain(ws, step, x_post, W):
    """K_t = the lower rows of K̃ of (3.30) for the weight W, guarded by the previous gain."""
    n, p = ws.n, step.p
    K_tilde_prev = ca.vertcat(ca.SX.zeros(n, 2 * n), step.K_prev)
    K_tilde, guarded = energy_gain.energy_gain_kernel(ws)(
        W, step.x_d - x_post, p["E"], p["Q_t"], K_tilde_prev, p["eps_gain"])
    return K_tilde[n:, :], guarded


def _thesis_gain(ws, step, x_post):
    W = sde.drift_jacobian(ws, x_post, step.tau_prev, step.theta)    # at x̂ and τ_{k−1}
    return _energy_gain(ws, step, x_post, W)


def _lyapunov_gain(ws, step, x_post):
    return _energy_gain(ws, step, x_post,
                        energy_gain.lyapunov_S(ws.n, step.p["omega0"], step.p["zeta0"]))


def _fixed_gain(ws, step, x_post):
    I, w, z = ca.SX.eye(ws.n), step.p["omega0"], step.p["zeta0"]
    return ca.horzcat(w ** 2 * I, 2 * z * w * I), 0


def _workbook_gain(ws, step, x_post):
    return ca.horzcat(ca.diag(step.p["wb_kp"]), ca.diag(step.p["wb_kd"])), 0


THESIS = LawSpec(
    name="thesis", doc="computed torque with the energy gain (3.30), W = psi_jac as printed",
    gain=_thesis_gain, torque=_ctc, ctrl=(ENERGY, EPS_GAIN, Q_T),
    functions=lambda ws: [energy_gain.gain_thesis(ws.n)])
LYAPUNOV = LawSpec(
    name="lyapunov", doc="computed torque with the energy gain, W = S of the nominal loop",
    gain=_lyapunov_gain, torque=_ctc, ctrl=(OMEGA0, ZETA0, ENERGY, EPS_GAIN, Q_T),
    functions=lambda ws: [energy_gain.gain_lyapunov(ws.n)])
FIXED = LawSpec(
    name="fixed", doc="computed torque with Kp = ω0² I, Kd = 2ζ0ω0 I",
    gain=_fixed_gain, torque=_ctc, ctrl=(OMEGA0, ZETA0))
WORKBOOK = LawSpec(
    name="workbook", doc="the workbook's independent-joint PD plus gravity, low-pass velocity",
    gain=_workbook_gain, torque=lambda ws, step, x_post, K: pd_gravity_torque(
        ws, x_post, step.x_d, K, step.theta),
    ctrl=(WB_KP, WB_KD), observer="lowpass")


def generated(ws, *, sx_only: bool = False) -> dict[str, list]:
    """The ``gain`` group: what each registered law adds, then the computed torque that the
    computed-torque laws share."""
    fns = [fn for law in ws.registry.laws.values() if law.functions for fn in law.functions(ws)]
    return {"gain": fns + [ctc_torque(ws)]}
