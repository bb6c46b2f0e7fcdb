"""The observers a control loop runs, as specs: the continuous–discrete EKF, the thesis's
Kalman–Bucy form and the workbook's low-pass differentiator (their math is
:mod:`symbolic.stochastic.observers`), each split into ``correct`` at t_k and ``propagate`` to
t_{k+1}, with the ``ctrl`` keys it reads and the kernels it adds to the ``observer`` group.
Each is registered in :mod:`symbolic.control.registry`."""

from __future__ import annotations

from itogen.symbolic.control.loop_specs import Correction, CtrlKey, CtrlShape, ObserverSpec
from itogen.symbolic.stochastic.observers.cd_ekf import (
    RK4_VARIANT_MAX_N,
    ekf_correct,
    ekf_propagate,
)
from itogen.symbolic.stochastic.observers.common import measurement_is_finite
from itogen.symbolic.stochastic.observers.kalman_bucy import kalman_bucy_propagate
from itogen.symbolic.stochastic.observers.lowpass import lowpass_correct, lowpass_init


def _ekf_correct(ws, step) -> Correction:
    x_post, P_post, skipped = ekf_correct(ws)(step.z, step.x_hat, step.P, step.p["r_var"])
    return Correction(x_post, P_post, step.aux, skipped)


def _ekf_propagate(ws, step, x_post, P_post, tau):
    p = step.p
    return ekf_propagate(ws, scheme=ws.options.ekf_scheme)(x_post, P_post, tau, p["dt"],
                                                           p["sigma_w"], p["sigma_a"],
                                                           step.theta)


def _ekf_functions(ws):
    return [ekf_correct(ws), ekf_propagate(ws, scheme=ws.options.ekf_scheme)]


def _ekf_variants(ws):
    if ws.n <= RK4_VARIANT_MAX_N and ws.options.ekf_scheme != "rk4":
        return [ekf_propagate(ws, scheme="rk4")]
    return []


CD_EKF = ObserverSpec(
    name="cd-ekf",
    doc="continuous–discrete EKF: Joseph update, L-stable prediction, P by a congruence",
    correct=_ekf_correct, propagate=_ekf_propagate,
    functions=_ekf_functions, variants=_ekf_variants)


def _kb_correct(ws, step) -> Correction:
    # The measurement enters over the coming sample (propagate), not at t_k.
    return Correction(step.x_hat, step.P, step.aux, 1 - measurement_is_finite(step.z))


def _kb_propagate(ws, step, x_post, P_post, tau):
    p = step.p
    x_next, P_next, _ = kalman_bucy_propagate(ws)(step.z, x_post, P_post, tau, p["dt"],
                                                  p["sigma_w"], p["sigma_a"], p["r_var"],
                                                  step.theta)
    return x_next, P_next


#: Its ten substeps make most of the generated C of a loop, so only the lyapunov law gets it,
#: and only for models that ask (``GenerateOptions(observers=("kalman-bucy",))``).
KALMAN_BUCY = ObserverSpec(
    name="kalman-bucy",
    doc="the thesis's Kalman–Bucy observer (4.14), z held, split into stable substeps",
    correct=_kb_correct, propagate=_kb_propagate, suffix="_kb", on_request=True,
    laws=("lyapunov",), functions=lambda ws: [kalman_bucy_propagate(ws)])


OMEGA_C = CtrlKey("lp_omega_c", CtrlShape.SCALAR, "rad/s", "low-pass cut-off ω_c",
                  scenario="workbook.omega_c", rule="positive")
ZETA_C = CtrlKey("lp_zeta_c", CtrlShape.SCALAR, "", "low-pass damping ζ_c",
                 scenario="workbook.zeta_c", rule="positive")


def _lowpass_correct(ws, step) -> Correction:
    p = step.p
    x_post, aux_next, skipped = lowpass_correct(ws)(step.z, step.x_hat, step.aux, p["dt"],
                                                    p["lp_omega_c"], p["lp_zeta_c"])
    return Correction(x_post, step.P, aux_next, skipped)


LOWPASS = ObserverSpec(
    name="lowpass",
    doc="raw position and a low-pass-differentiated velocity (the workbook's)",
    correct=_lowpass_correct, propagate=lambda ws, step, x_post, P_post, tau: (x_post, P_post),
    ctrl=(OMEGA_C, ZETA_C), choosable=False,
    functions=lambda ws: [lowpass_correct(ws), lowpass_init(ws)])


def generated(ws, *, sx_only: bool = False) -> dict[str, list]:
    """The ``observer`` group: every generated observer's kernels, in registration order, then
    their variants (alternative forms, for comparison)."""
    specs = [obs for obs in ws.registry.observers.values()
             if not obs.on_request or obs.name in ws.options.observers]
    kernels = [fn for obs in specs if obs.functions for fn in obs.functions(ws)]
    variants = [fn for obs in specs if obs.variants for fn in obs.variants(ws)]
    return {"observer": kernels + variants}
