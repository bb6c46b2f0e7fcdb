"""The workbook's estimate: raw encoder position and a low-pass-differentiated velocity
(thesis §4.4 (i))."""

from __future__ import annotations

import casadi as ca

from itogen.symbolic.kernels import JOINTS, SCALAR, STATE, kernel
from itogen.symbolic.stochastic.observers.common import measurement_is_finite


def lowpass_coefficients(dt, omega_c, zeta_c):
    """Tustin discretisation of ω_c² s / (s² + 2ζ_c ω_c s + ω_c²) (workbook §4.4 (i)).

    Returns normalised ``(b0, b1, b2, a1, a2)`` of y_k = b0 u_k + b1 u_{k−1} + b2 u_{k−2}
    − a1 y_{k−1} − a2 y_{k−2}.
    """
    K = 2 / dt                                  # s = K (z − 1)/(z + 1)
    w2 = omega_c**2
    a0 = K**2 + 2 * zeta_c * omega_c * K + w2
    return (w2 * K / a0, 0, -w2 * K / a0, (2 * w2 - 2 * K**2) / a0,
            (K**2 - 2 * zeta_c * omega_c * K + w2) / a0)


@kernel("x_post", "aux_next", "skipped")
def lowpass_correct(ws, z: JOINTS, x_prev: STATE, aux: STATE, dt: SCALAR, omega_c: SCALAR,
                    zeta_c: SCALAR):
    """Workbook estimate: raw position, low-pass-differentiated velocity (transposed DF-II).

    ``aux = [s1; s2]`` (2n) is the filter state; a non-finite z repeats the last position.
    """
    n = ws.n
    ok = measurement_is_finite(z)
    u = ca.if_else(ok, z, x_prev[:n])
    b0, b1, b2, a1, a2 = lowpass_coefficients(dt, omega_c, zeta_c)
    s1, s2 = aux[:n], aux[n:]
    v = b0 * u + s1
    s1_next = b1 * u - a1 * v + s2
    s2_next = b2 * u - a2 * v
    return ca.vertcat(u, v), ca.vertcat(s1_next, s2_next), 1 - ok


@kernel("aux", plain={})
def lowpass_init(ws, q0: JOINTS, dt: SCALAR, omega_c: SCALAR, zeta_c: SCALAR):
    """Filter state at rest at position q0 (zero velocity output)."""
    _, b1, b2, _, _ = lowpass_coefficients(dt, omega_c, zeta_c)
    return ca.vertcat((b1 + b2) * q0, b2 * q0)
