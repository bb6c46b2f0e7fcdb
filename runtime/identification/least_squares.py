"""The inverse-dynamics estimators of ``itogen identify``: the classic IDIM-WLS on filtered
derivatives, and the physically consistent fit solved with IPOPT.

IDIM (Gautier & Khalil 1990; Gautier 1997): the encoders through a zero-phase Butterworth
low-pass (forward and backward, so no lag), q̇ and q̈ by central differences of the filtered q,
the torques through the same low-pass (what the model does not hold, the noise above the
cut-off, leaves both sides alike), then τ = W_b(q, q̇, q̈) β + e. WLS weighs each joint by the
inverse of its residual variance from an ordinary fit first, σ_j² = ‖e_j‖²/(K − r/n), and
Cov β = (W_bᵀ Σ⁻¹ W_b)⁻¹. That σ is the one the classic method reports; on closed-loop data
it is optimistic, because the low-passed derivatives and the commanded torque are not the
arm's (the process noise moves q without appearing in τ).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

#: The low-pass of the filtered derivatives [Hz] and its order (zero phase: twice the order).
CUTOFF_HZ = 10.0
ORDER = 4
#: Samples dropped at each end of a record [s], three time constants 1/f_c of the low-pass:
#: the padding reflects the record about its end, which keeps q and q̇ but flips q̈, and the
#: filter spreads that kink over its time constant.
EDGE_S = 0.3


@dataclass(frozen=True)
class Filtered:
    """A record's states and torques through the low-pass, its ends dropped (rows: samples)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray


def filtered(t, q, tau, dt: float, *, cutoff: float = CUTOFF_HZ) -> Filtered:
    """q, q̇, q̈ and τ of a record as IDIM takes them (module docstring)."""
    nyquist = 0.5 / dt
    sos = scipy.signal.butter(ORDER, min(cutoff / nyquist, 0.99), output="sos")
    # padded by three of the filter's time constants 1/f_c: the default pad (a few samples)
    # leaves the end's transient hundreds of samples long at a low cut-off
    pad = min(len(t) - 1, int(round(3 / (cutoff * dt))))
    qf = scipy.signal.sosfiltfilt(sos, q, axis=0, padlen=pad)
    qd = np.gradient(qf, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    tf = scipy.signal.sosfiltfilt(sos, tau, axis=0, padlen=pad)
    edge = min(int(round(EDGE_S / dt)), len(t) // 4)
    keep = slice(edge, len(t) - edge)
    return Filtered(t=t[keep], q=qf[keep], qd=qd[keep], qdd=qdd[keep], tau=tf[keep])


def minimum_samples(cutoff: float, dt: float) -> int:
    """The fewest samples :func:`filtered` takes: three lengths of its end transient."""
    return 3 * max(3 * (2 * ORDER + 1), int(round(EDGE_S / dt)))


@dataclass(frozen=True)
class LeastSquares:
    """β (over the fitted base columns), its covariance, the per-joint residual σ [N·m] and
    the condition number of the weighted, column-scaled W_b."""

    beta: np.ndarray
    cov: np.ndarray
    sigma_joint: np.ndarray
    condition: float


def wls(W_b: np.ndarray, tau: np.ndarray, n: int) -> LeastSquares:
    """IDIM-WLS of τ (K × n) on W_b ((K·n) × r, sample by sample, as ``stacked`` gives it)."""
    y = np.asarray(tau, float).reshape(-1)
    K, r = len(y) // n, W_b.shape[1]
    beta = np.linalg.lstsq(W_b, y, rcond=None)[0]
    e = (y - W_b @ beta).reshape(K, n)
    sigma = np.sqrt((e ** 2).sum(axis=0) / max(K - r / n, 1.0))
    sigma = np.maximum(sigma, 1e-12 * max(sigma.max(), 1e-300))
    w = np.tile(1 / sigma, K)
    A = W_b * w[:, None]
    beta, *_ = np.linalg.lstsq(A, y * w, rcond=None)
    e = (y - W_b @ beta).reshape(K, n)
    sigma = np.sqrt((e ** 2).sum(axis=0) / max(K - r / n, 1.0))
    A = W_b * np.tile(1 / sigma, K)[:, None]
    cov = np.linalg.pinv(A.T @ A)
    return LeastSquares(beta=beta, cov=cov, sigma_joint=sigma,
                        condition=scaled_condition(A))


def scaled_condition(A: np.ndarray) -> float:
    """cond(A) with its columns scaled to unit norm (units do not count)."""
    norms = np.linalg.norm(A, axis=0)
    return float(np.linalg.cond(A / np.where(norms > 0, norms, 1.0)))


#: The log-det prior's weights λ that :func:`consistent` tries (relative to the record's
#: sample count, so that a weight means the same for a short and a long record).
WEIGHTS = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0)


def solve_consistent(W: np.ndarray, y: np.ndarray, prior: np.ndarray, inertial: int, *,
                     weight: float, start=None, friction_positive=True,
                     fixed: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The standard parameters p = (π, φ) that minimise ½‖W p − y‖² + λ Σ_b D(J_b ‖ J_b⁰) with
    every body a real body (log-Cholesky; Rucker & Wensing 2022), by IPOPT. W's rows are
    already weighted (σ = 1). Viscous and dry friction are kept ≥ 0 (``friction_positive``).
    ``start``: a warm start in the fit's own coordinates x (the previous λ's solution);
    ``fixed``: friction entries of p (index → value) held. Returns (p, x)."""
    from itogen.symbolic.identification.consistent_fit import fit_parameters

    fit, solver = _consistent_solver(prior, inertial)
    if W.shape != (len(y), len(prior)):
        raise ValueError(f"W must be {len(y)} × {len(prior)}, got {W.shape}")
    size = fit.x0.size
    lbx, ubx = np.full(size, -np.inf), np.full(size, np.inf)
    if friction_positive:
        friction = np.arange(size - (len(prior) - inertial), size)
        for k in friction:
            if (k - friction[0]) % 3 in (0, 1):          # f_v, f_c ≥ 0; f_o free
                lbx[k] = 0.0
    offset = size - (len(prior) - inertial) - inertial       # x's friction starts at k - this
    for k, value in (fixed or {}).items():
        if k < inertial:
            raise ValueError("only friction entries of p can be held")
        lbx[k + offset] = ubx[k + offset] = value
    x0 = np.clip(fit.x0 if start is None else start, lbx, ubx)
    x = np.array(solver(x0=x0, lbx=lbx, ubx=ubx,
                        p=fit_parameters(W, y, sigma=1.0, weight=weight))["x"]).ravel()
    return np.array(fit.standard(x)).ravel(), x


def _consistent_solver(prior: np.ndarray, inertial: int):
    """The consistent fit's NLP for a URDF's ``prior`` and its IPOPT solver, built once per
    URDF (the record and the weight are the NLP's parameters)."""
    import casadi as ca

    from itogen.symbolic.identification.consistent_fit import consistent_problem

    key = (np.asarray(prior, float).tobytes(), inertial)
    if key not in _SOLVERS:
        fit = consistent_problem(prior[:inertial], prior[inertial:])
        _SOLVERS.clear()                               # one URDF at a time
        _SOLVERS[key] = fit, ca.nlpsol(
            "consistent", "ipopt", fit.problem,
            {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
             "show_eval_warnings": False, "ipopt.max_iter": 500, "ipopt.tol": 1e-10})
    return _SOLVERS[key]


_SOLVERS: dict = {}
