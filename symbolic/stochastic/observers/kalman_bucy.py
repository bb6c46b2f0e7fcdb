"""The thesis's continuous observer (eq. 4.14) over each sample, z held: substeps that split
its prediction from its measurement term, each solved stably."""

from __future__ import annotations

from itogen.symbolic.kernels import JOINT_MATRIX, JOINTS, SCALAR, STATE, STATE_MATRIX, THETA, kernel
from itogen.symbolic.stochastic.observers.cd_ekf import ekf_propagate, joseph_update
from itogen.symbolic.stochastic.observers.common import measurement_is_finite, measurement_matrix

#: Substeps of the Kalman–Bucy observer per sample: the splitting's error is O(h), h = dt/10.
KB_SUBSTEPS = 10


# The x̂ and P ports keep the symbol names x_post, P_post of the earlier generated bundles.
@kernel("x_next", "P_next", "skipped")
def kalman_bucy_propagate(ws, z: JOINTS, x_hat: STATE.named("x_post"),
                          P: STATE_MATRIX.named("P_post"), tau: JOINTS, dt: SCALAR,
                          sigma_w: JOINT_MATRIX, sigma_a: SCALAR, r_var: SCALAR,
                          theta: THETA, *,
                          n_steps=KB_SUBSTEPS):
    r"""The thesis's continuous observer (eq. 4.14) over one sample, z held:

    .. math:: \\dot{\\hat x} = \\psi + P H^T S_v^{-1}(z - H\\hat x),\\;
              \\dot P = AP + PA^T + \\tilde G\\tilde G^T - P H^T S_v^{-1} H P,\\; S_v = R\\,dt

    by ``n_steps`` substeps of length h = dt/n_steps, each the prediction alone (the EKF's
    L-stable step, :func:`~symbolic.stochastic.observers.cd_ekf.ekf_propagate`) then the measurement
    term alone, which over h is exactly a Kalman update with the covariance S_v/h = R·n_steps
    (Ṗ = −P HᵀS_v⁻¹HP integrates to P⁻¹ + h HᵀS_v⁻¹H). Departs from RK4 substeps of (4.14):
    those overshoot P below zero once h·P/S_v ≳ 1 (p_position = 2e-6 at Test A's R already
    made NaN); this splitting keeps P positive semidefinite for any P, R and damping, at an
    O(h) splitting error. A non-finite z drops the measurement terms.
    """
    H = measurement_matrix(ws.n)
    h = dt / n_steps
    propagate = ekf_propagate(ws, scheme=ws.options.ekf_scheme)
    x, Pk = x_hat, P
    for _ in range(n_steps):
        x, Pk = propagate(x, Pk, tau, h, sigma_w, sigma_a, theta)
        x, Pk, _ = joseph_update(z, x, Pk, H, r_var * n_steps)
    return x, Pk, 1 - measurement_is_finite(z)
