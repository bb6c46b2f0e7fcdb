"""The external torque as a stochastic state: an EKF over [q; q̇; τ_ext] from encoders and the
commanded torque, and the ``force`` group: the EKF's step, its likelihood, and the momentum
observer that is its yardstick (:mod:`.momentum_observer`), generated for every model and
compiled on first use.

τ_ext is a mean-reverting (Ornstein–Uhlenbeck) torque, dτ_ext = −τ_ext/T_c dt + σ_f dW_f, a
random walk for 1/T_c = 0; it enters the arm as the commanded τ does:

.. math:: d\\dot q = M^{-1}(\\tau + \\tau_{ext} - N)\\,dt + (M^{-1}\\Sigma_w + \\sigma_a I)\\,dB

The prediction is the control loop's L-stable ROS2 step
(:func:`~symbolic.stochastic.observers.cd_ekf.rosenbrock_step`) extended by the τ_ext rows:
W = I − γΔJ keeps its block structure, so the same n × n factorization serves, and the step
stays stable for any damping a URDF gives.
"""

from __future__ import annotations

import casadi as ca

from itogen.symbolic.dynamics import linalg
from itogen.symbolic.dynamics.friction import coulomb_torque
from itogen.symbolic.dynamics.linalg import gaussian_nll
from itogen.symbolic.entries import mapaccum_entry
from itogen.symbolic.force.momentum_observer import momentum, momentum_observer_step
from itogen.symbolic.kernels import (
    FORCE_MATRIX,
    FORCE_STATE,
    JOINT_MATRIX,
    JOINTS,
    SCALAR,
    THETA,
    kernel,
)
from itogen.symbolic.stochastic import sde
from itogen.symbolic.stochastic.observers.cd_ekf import ROS2_GAMMA, joseph_update
from itogen.symbolic.stochastic.observers.common import symmetric_product as sym_product


def force_drift(ws, x, tau, rate, coulomb, v_eps, theta, load=None):
    """[q̇; M⁻¹(τ + τ_ext − f_c tanh(q̇/v_ε) − N); −τ_ext/T_c] of the augmented state
    x = [q; q̇; τ_ext]. ``load``: where the unknown is a force f at a point (x = [q; q̇; f]),
    ``load(q, f) -> (τ_ext, B, D)`` with τ_ext = B(q) f and D = ∂τ_ext/∂q
    (:func:`contact_load`)."""
    n = ws.n
    friction, _ = coulomb_torque(x[n:2 * n], coulomb, v_eps)
    f = x[2 * n:]
    external = f if load is None else load(x[:n], f)[0]
    psi = ws.function("psi")(x[:2 * n], tau + external - friction, theta)
    return ca.vertcat(psi, -rate * f)


def force_rosenbrock_step(ws, x, tau, dt, rate, coulomb, v_eps, theta, load=None):
    r"""One ROS2 step of the augmented drift and its transition matrix Φ, with

    .. math:: J = \begin{bmatrix} 0 & I & 0 \\ F_q & F_v & M^{-1} \\ 0 & 0 & -c \end{bmatrix},
              \quad c = 1/T_c

    W y = b is solved by rows: y_f = b_f/(1 + γΔc), then the velocity rows through the n × n
    Schur complement M − γΔ M F_v − γ²Δ² M F_q with right side M(b_v + γΔ F_q b_q) + γΔ y_f
    (M M⁻¹ y_f needs no inverse), then y_q = b_q + γΔ y_v. The dry friction's slope S enters
    F_v as −M⁻¹S, so M F_v is M F_v(ψ) − S and a steep friction (small v_ε) is as stable as
    a stiff damping.

    With a ``load`` (:func:`force_drift`), τ_ext = B(q) f: J's τ_ext column is M⁻¹B, F_q
    gains M⁻¹D, so M F_q gains D, and the right side is M(b_v + γΔ F_q b_q) + γΔ D b_q +
    γΔ B y_f.
    """
    n, g = ws.n, ROS2_GAMMA * dt
    xs, f = x[:2 * n], x[2 * n:]
    k = f.shape[0]
    friction, slope = coulomb_torque(xs[n:], coulomb, v_eps)
    external, B, D = (f, None, None) if load is None else load(xs[:n], f)
    A = sde.drift_jacobian(ws, xs, tau + external - friction, theta)
    M = ws.function("M")(xs[:n], theta)
    M_inv = linalg.spd_solve(M, ca.SX.eye(n))
    Fq, Fv = A[n:, :n], A[n:, n:]
    MFq = M @ Fq if D is None else M @ Fq + D
    factors = linalg.lu_factor(M - g * (M @ Fv - ca.diag(slope)) - g ** 2 * MFq)
    A = ca.vertcat(A[:n, :], ca.horzcat(Fq if D is None else Fq + M_inv @ D,
                                        Fv - M_inv @ ca.diag(slope)))
    damp = 1 / (1 + g * rate)                              # per component (rate: k-vector)

    def solve_W(b):
        y_f = ca.diag(damp) @ b[2 * n:, :]
        right = M @ (b[n:2 * n, :] + g * (Fq @ b[:n, :]))
        right += g * y_f if B is None else g * (D @ b[:n, :]) + g * (B @ y_f)
        y_v = linalg.lu_solve(factors, right)
        return ca.vertcat(b[:n, :] + g * y_v, y_v, y_f)

    k1 = solve_W(force_drift(ws, x, tau, rate, coulomb, v_eps, theta, load))
    k2 = solve_W(force_drift(ws, x + dt * k1, tau, rate, coulomb, v_eps, theta, load) - 2 * k1)
    x_next = x + 1.5 * dt * k1 + 0.5 * dt * k2
    J = ca.vertcat(ca.horzcat(A, ca.vertcat(ca.SX.zeros(n, k), M_inv if B is None
                                            else M_inv @ B)),
                   ca.horzcat(ca.SX.zeros(k, 2 * n), -ca.diag(rate)))
    Phi = solve_W(solve_W(ca.SX.eye(2 * n + k) + (1 - 2 * ROS2_GAMMA) * dt * J))
    return x_next, Phi


def _noise(ws, q, sigma_w, sigma_a, sigma_f, theta):
    """G̃G̃ᵀ of the augmented state: the arm's velocity noise and σ_f² on τ_ext."""
    n = ws.n
    G = sde.noise_map(ws, q, sigma_w, sigma_a, theta)
    return ca.diagcat(ca.SX.zeros(n, n), sym_product(G, G), ca.diag(sigma_f ** 2))


@kernel("x_post", "P_post", "x_next", "P_next", "Phi", "nu", "S", "skipped")
def force_observer_step(ws, z: JOINTS, tau: JOINTS, x_hat: FORCE_STATE, P: FORCE_MATRIX,
                        dt: SCALAR, r_var: SCALAR, sigma_w: JOINT_MATRIX, sigma_a: SCALAR,
                        sigma_f: JOINTS, rate: JOINTS, coulomb: JOINTS, v_eps: SCALAR,
                        theta: THETA):
    """Sample k: the update with the encoders z_k (H = [I 0 0], R = r I; skipped for a
    non-finite z), then the prediction to t_{k+1} with the commanded τ_k held, P by the
    congruence of the control loop's EKF (PSD by construction):
    P⁻ = Φ(P + Δ/2 Q₀)Φᵀ + Δ/2 Q₁.

    ``x_post`` (3n) holds τ̂_ext(t_k) in its last n entries and ``P_post`` its covariance;
    ``sigma_f`` [N·m·s^-½] the per-joint intensity of τ_ext's noise, ``rate`` = 1/T_c [1/s]
    (0: a random walk); ``coulomb`` [N·m] the joints' dry friction f_c and ``v_eps`` [rad/s]
    its smoothing velocity (f_c tanh(q̇/v_ε) is taken off the torque, so that a URDF's
    declared friction is not estimated as τ_ext). The other ports are the control loop's
    EKF's. ``Phi`` is the step's
    transition matrix, which a fixed-interval smoother needs (x_{k+1} − x̂⁻ ≈ Φ(x_k − x̂⁺));
    ``nu`` = z − q̂⁻ and ``S`` = H P⁻ Hᵀ + R the innovation and its covariance, whose Gaussian
    likelihood over a record (Schweppe's prediction-error form) is the noise levels' MLE, as
    Chapter 6 estimates its gains."""
    return observer_step(ws, z, tau, x_hat, P, dt, r_var, sigma_w, sigma_a, sigma_f, rate,
                         coulomb, v_eps, theta)


def observer_step(ws, z, tau, x_hat, P, dt, r_var, sigma_w, sigma_a, sigma_f, rate, coulomb,
                  v_eps, theta, load=None):
    """:func:`force_observer_step`'s outputs, for any unknown: τ_ext (``load`` None) or a force
    f at a point (x = [q; q̇; f], ``load`` as :func:`force_drift` takes it)."""
    x_post, P_post, nu, S, skipped = _update(ws, z, x_hat, P, r_var)
    x_next, Phi = force_rosenbrock_step(ws, x_post, tau, dt, rate, coulomb, v_eps, theta, load)
    Q0 = _noise(ws, x_post[:ws.n], sigma_w, sigma_a, sigma_f, theta)
    Q1 = _noise(ws, x_next[:ws.n], sigma_w, sigma_a, sigma_f, theta)
    P_next = sym_product(Phi @ (P_post + dt / 2 * Q0), Phi) + dt / 2 * Q1
    return x_post, P_post, x_next, P_next, Phi, nu, S, skipped


def _update(ws, z, x_hat, P, r_var):
    """The encoders' update (H = [I 0 0], :func:`joseph_update`), its innovation and S."""
    n, m = ws.n, x_hat.shape[0]
    H = ca.horzcat(ca.SX.eye(n), ca.SX.zeros(n, m - n))
    x_post, P_post, skipped = joseph_update(z, x_hat, P, H, r_var)
    return x_post, P_post, z - x_hat[:n], P[:n, :n] + r_var * ca.SX.eye(n), skipped


@kernel("x_post", "P_post", "nu", "S")
def force_observer_update(ws, z: JOINTS, x_hat: FORCE_STATE, P: FORCE_MATRIX, r_var: SCALAR):
    """:func:`force_observer_step`'s update alone (the same outputs): what the two-mode filter
    (runtime/c/force_imm.c) runs for each mode before it mixes them."""
    return _update(ws, z, x_hat, P, r_var)[:4]


@kernel("x_next", "Phi", "Q")
def force_observer_predict(ws, x_post: FORCE_STATE, tau: JOINTS, dt: SCALAR,
                           sigma_w: JOINT_MATRIX, sigma_a: SCALAR, sigma_f: JOINTS,
                           rate: JOINTS, coulomb: JOINTS, v_eps: SCALAR, theta: THETA):
    """:func:`force_observer_step`'s prediction alone, from x⁺ with no covariance: x⁻, Φ and
    the noise it adds, Q = Φ (Δ/2 Q₀) Φᵀ + Δ/2 Q₁, so that P⁻ = Φ P⁺ Φᵀ + Q for any P⁺ — what
    the two-mode filter needs from each mode's mixed start, without the step's products with
    P (a quarter of its instructions for the xArm7)."""
    n = ws.n
    x_next, Phi = force_rosenbrock_step(ws, x_post, tau, dt, rate, coulomb, v_eps, theta)
    Q0 = _noise(ws, x_post[:n], sigma_w, sigma_a, sigma_f, theta)
    Q1 = _noise(ws, x_next[:n], sigma_w, sigma_a, sigma_f, theta)
    return x_next, Phi, sym_product(Phi @ (dt / 2 * Q0), Phi) + dt / 2 * Q1


@kernel("Q_delta")
def force_observer_mode_noise(ws, Phi: FORCE_MATRIX, dt: SCALAR, variance: JOINTS):
    """What a change ``variance`` of σ_f² (per joint, either sign) adds to
    :func:`force_observer_predict`'s Q at the same Φ: Φ (Δ/2 D) Φᵀ + Δ/2 D, D = diag(0, 0,
    ``variance``), Q being linear in σ_f² (:func:`_noise`). The two-mode filter predicts both
    modes from one linearisation, and takes the contact mode's Q as the free mode's plus
    this, for the price of a rank-n product, not of a second prediction."""
    n = ws.n
    D = ca.diagcat(ca.SX.zeros(2 * n, 2 * n), ca.diag(variance))
    return sym_product(Phi @ (dt / 2 * D), Phi) + dt / 2 * D


@kernel("x_next", "P_next", "nll")
def force_nll_step(ws, x_hat: FORCE_STATE, P: FORCE_MATRIX, z: JOINTS, tau: JOINTS,
                   weight: SCALAR, dt: SCALAR, r_var: SCALAR, sigma_w: JOINT_MATRIX,
                   sigma_a: SCALAR, sigma_f: JOINTS, rate: JOINTS, coulomb: JOINTS,
                   v_eps: SCALAR, theta: THETA):
    """:func:`force_observer_step`, with its innovation's negative log-likelihood
    ``nll`` = −log N(ν; 0, S) × ``weight`` (0 or 1: the first sample, which has no prediction,
    and the padding after a record's end count 0) in place of the per-sample outputs: what the
    noise levels' MLE sums over a record."""
    out = force_observer_step(ws)(z=z, tau=tau, x_hat=x_hat, P=P, dt=dt, r_var=r_var,
                                  sigma_w=sigma_w, sigma_a=sigma_a, sigma_f=sigma_f, rate=rate,
                                  coulomb=coulomb, v_eps=v_eps, theta=theta)
    nll = ca.if_else(weight > 0, weight * gaussian_nll(out["nu"], out["S"]), 0)
    return out["x_next"], out["P_next"], nll


#: Samples per generated ``force_filter_nll`` call; a longer record chains calls.
NLL_CHUNK = 500


def force_filter_nll_function(ws, chunk: int = NLL_CHUNK) -> ca.Function:
    """``force_filter_nll``: ``chunk`` samples of :func:`force_nll_step` by one ``mapaccum``
    (x̂ and P carried; z, τ, weight one column per sample; the rest shared). Outputs
    ``x_all``, ``P_all``, the state after each sample (the last column continues the record),
    and each sample's ``nll`` (1 × chunk)."""
    step = force_nll_step(ws)
    accum = step.mapaccum("accum", chunk, 2)
    per_sample = ("z", "tau", "weight")
    args = {name: (ca.MX.sym(name, step.size1_in(name), chunk) if name in per_sample
                   else ca.MX.sym(name, step.sparsity_in(name))) for name in step.name_in()}
    x, P, nll = accum(*args.values())
    return ca.Function("force_filter_nll", list(args.values()), [x, P, nll], list(args),
                       ["x_all", "P_all", "nll"])


def generated(ws, *, sx_only: bool = False) -> dict[str, list]:
    """The force EKF's step, its update and its prediction apart and the noise a change of σ_f
    adds (the two-mode filter's), its likelihood over a chunk of samples (what the noise fit
    calls; left out when ``sx_only``), and the momentum observer."""
    entries = [force_observer_step(ws), force_observer_update(ws), force_observer_predict(ws),
               force_observer_mode_noise(ws), momentum_observer_step(ws), momentum(ws)]
    if not sx_only:
        entries.append(mapaccum_entry(force_nll_step(ws), force_filter_nll_function(ws),
                                      NLL_CHUNK, accumulated=2))
    return {"force": entries}
