"""Maximum-likelihood estimation of a slave robot's PD gains and of the environment force
(thesis Ch. 6), from simulation or from recorded data.

The record enters only through generated per-sample functions accumulated over chunks in
compiled code (normal equations, residuals); Python sees a few 8 × 8 matrices.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from itogen.runtime.core.errors import ItogenError, require_positive
from itogen.runtime.core.fastcall import chunked_call
from itogen.runtime.core.loader import GeneratedModel
from itogen.runtime.core.records import Record, refuse_non_finite

METHODS = ("ls", "linearized", "nlp")
#: Condition number of the information matrix beyond which a record is refused.
MAX_CONDITION = 1e12


class EstimationError(ItogenError):
    """The record cannot identify the gains (too short, no excitation)."""


@dataclass
class Estimate:
    """κ̂ = [vec Kp; vec Kd], σ_E, and the information that goes with them."""

    method: str
    Kp: np.ndarray
    Kd: np.ndarray
    sigma_e: float
    sigma_e_estimated: bool
    crlb: np.ndarray                # covariance bound of κ (2n² × 2n²) = σ_E² J₀⁻¹
    condition: float
    extra: dict = field(default_factory=dict)
    fixed: np.ndarray | None = None  # κ entries held at 0 (structure "diagonal"), not estimated

    @property
    def kappa(self) -> np.ndarray:
        return np.concatenate([self.Kp.ravel(order="F"), self.Kd.ravel(order="F")])

    def crlb_std(self) -> tuple[np.ndarray, np.ndarray]:
        """The CRLB std of Kp and Kd; NaN where an entry was fixed, not estimated."""
        n = self.Kp.shape[0]
        std = np.sqrt(np.diag(self.crlb))
        if self.fixed is not None:
            std = np.where(self.fixed, np.nan, std)
        return std[: n * n].reshape(n, n, order="F"), std[n * n:].reshape(n, n, order="F")


def _regression_columns(record: Record) -> dict:
    """The per-sample inputs q_s[k], q_s[k+1], q_s[k+2], q_m[k..k+2], τ[k+2], k = 0…N−3."""
    qs, qm, tau = record.qs, record.qm, record.tau
    return {"qs0": qs[:, :-2], "qs1": qs[:, 1:-1], "qs2": qs[:, 2:], "qm0": qm[:, :-2],
            "qm1": qm[:, 1:-1], "qm2": qm[:, 2:], "tau_mo2": tau[:, 2:]}


def _neutral_sample(gen: GeneratedModel, dt: float):
    """A sample that adds exactly nothing to the normal equations: slave and master at rest at
    q = 0 (δq = 0, so X̃ = 0) with τ = N(0, 0), so that ξ̃ = 0 too."""
    n = gen.n
    zero = np.zeros(n)
    tau = np.ravel(gen.fast("N")(q=zero, qdot=zero, theta=gen.theta_nominal)["N"])
    return {**{k: zero for k in ("qs0", "qs1", "qs2", "qm0", "qm1", "qm2")}, "tau_mo2": tau}


def sufficient_statistics(gen: GeneratedModel, record: Record, *, linearized: bool = False):
    """J₀ (2n² × 2n²), b₀ (2n²), c₀ of the whitened normal equations, in compiled code."""
    name = "linearized_normal_equations" if linearized else "normal_equations"
    out = chunked_call(gen, name, _regression_columns(record),
                       {"dt": record.dt, "theta": gen.theta_nominal}, reduce=True,
                       neutral=None if linearized else _neutral_sample(gen, record.dt))
    return out["J0"], np.ravel(out["b0"]), float(np.ravel(out["c0"])[0])


def _check_information(J0: np.ndarray, b0: np.ndarray, c0: float) -> float:
    """The condition number of the information matrix J₀; a non-finite, singular or badly
    conditioned one (scaled to a unit diagonal) is refused (:class:`EstimationError`)."""
    if not (np.all(np.isfinite(J0)) and np.all(np.isfinite(b0)) and np.isfinite(c0)):
        raise EstimationError(
            "the normal equations are not finite (their sums overflow): the record's slave "
            "error or master torque is too large to estimate from — a slave that diverged")
    try:
        cond = float(np.linalg.cond(J0))
        # Identifiability does not depend on the gains' units: the condition number of J₀
        # scaled to a unit diagonal (a 6-joint arm's light and heavy joints spread raw J₀'s
        # over 1e12 with every gain identifiable: Z1, 3.4e12 raw, 5.2e4 scaled).
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = 1 / np.sqrt(np.diag(J0))
            scaled = float(np.linalg.cond(scale[:, None] * J0 * scale[None, :]))
    except (np.linalg.LinAlgError, FloatingPointError):
        cond = scaled = np.inf
    if not np.isfinite(scaled) or scaled > MAX_CONDITION:
        raise EstimationError(
            f"the information matrix is singular or badly conditioned (condition number "
            f"{scaled:.3g} > {MAX_CONDITION:.0e} with its diagonal scaled to one): the record "
            "lacks excitation — the slave must deviate from the master in every joint, in "
            "position and velocity")
    return cond


def _split(kappa: np.ndarray, n: int):
    return (kappa[: n * n].reshape(n, n, order="F"), kappa[n * n:].reshape(n, n, order="F"))


def estimate(gen: GeneratedModel, record: Record, *, method: str = "ls",
             sigma_e: float | None = None, structure: str = "full") -> Estimate:
    """Estimate Kp, Kd (and σ_E when not given) from a record.

    Parameters
    ----------
    method : {"ls", "linearized", "nlp"}
        ``ls``: the exact conditional MLE (6.29). ``linearized``: the thesis's AR(2) form
        (6.13–6.24), biased by O(δq). ``nlp``: IPOPT on the negative log-likelihood.
    sigma_e : float, optional
        Environment-noise intensity σ_E [N·m·s^½]; estimated jointly when None.
    structure : {"full", "diagonal"}
        ``diagonal`` fixes the off-diagonal gains at zero (``nlp`` only).
    """
    if method not in METHODS:
        raise ItogenError(f"unknown method {method!r}; use one of {', '.join(METHODS)}")
    if structure != "full" and method != "nlp":
        raise ItogenError.naming("{structure} diagonal needs {method} nlp")
    check_sigma_e(sigma_e)
    n = record.n
    if record.samples - 2 < 2 * n:
        raise EstimationError(f"{record.samples} samples are too few for the {2 * n * n} gains "
                              f"(need at least {2 * n + 2})")
    refuse_non_finite(record, "the record")
    J0, b0, c0 = sufficient_statistics(gen, record)
    cond = _check_information(J0, b0, c0)
    count = n * (record.samples - 2)
    extra = {}
    if method == "nlp":
        kappa, log_sigma, extra = _solve_nlp(gen, J0, b0, c0, count, sigma_e, structure)
    elif method == "linearized":
        Jl, bl, cl = sufficient_statistics(gen, record, linearized=True)
        _check_information(Jl, bl, cl)
        ab = np.linalg.solve(Jl, bl)
        alpha, beta = _split(ab, n)
        kappa = np.concatenate([((alpha + beta) / record.dt**2).ravel(order="F"),
                                (alpha / record.dt).ravel(order="F")])
        res_lin = cl - 2 * ab @ bl + ab @ Jl @ ab
        log_sigma = None
        extra["sigma_e_linearized"] = float(np.sqrt(max(res_lin, 0.0) / count))
    else:
        kappa = np.linalg.solve(J0, b0)                                   # Eq. (6.29)
        log_sigma = None
    if sigma_e is None:
        if log_sigma is not None:
            sig = float(np.exp(log_sigma))
        else:   # σ̂_E² = (1/(nN)) Σ‖Y₀⁻¹(ξ − Xκ̂)‖²
            sig = float(np.sqrt(max(c0 - 2 * kappa @ b0 + kappa @ J0 @ kappa, 0.0) / count))
    else:
        sig = float(sigma_e)
    Kp, Kd = _split(kappa, n)
    fixed = None if structure == "full" else _off_diagonal_mask(n)
    return Estimate(method=method, Kp=Kp, Kd=Kd, sigma_e=sig, sigma_e_estimated=sigma_e is None,
                    crlb=sig**2 * _inverse_information(J0, fixed), condition=cond, extra=extra,
                    fixed=fixed)


def check_sigma_e(sigma_e: float | None) -> None:
    """A known σ_E must be a positive finite intensity: 0 makes the likelihood singular (CRLB
    0, RMS inf) and a negative one flips the whitened residual's sign."""
    require_positive(sigma_e, "sigma_e", "N·m·s^½")


def _off_diagonal_mask(n: int) -> np.ndarray:
    """The κ = [vec Kp; vec Kd] entries that are off-diagonal gains."""
    return ~np.concatenate([np.eye(n, dtype=bool).ravel(order="F")] * 2)


def _inverse_information(J0: np.ndarray, fixed: np.ndarray | None) -> np.ndarray:
    """J₀⁻¹, or with entries held fixed the inverse of the free entries' information (the
    constrained CRLB), zero in the fixed rows and columns."""
    if fixed is None:
        return np.linalg.inv(J0)
    free = ~fixed
    out = np.zeros_like(J0)
    out[np.ix_(free, free)] = np.linalg.inv(J0[np.ix_(free, free)])
    return out


def _solve_nlp(gen, J0, b0, c0, count, sigma_e, structure):
    """IPOPT on −log p (serialized solver, no symbolic import); returns κ, log σ or None."""
    m = J0.shape[0]
    n = int(round(np.sqrt(m / 2)))
    estimate_sigma = sigma_e is None
    solver = gen.mle_nlp_sigma if estimate_sigma else gen.mle_nlp
    # Start: zero gains; σ from the zero-gain residual.
    log_sigma0 = 0.5 * np.log(max(c0, 1e-300) / count)
    p = np.concatenate([J0.ravel(order="F"), b0, [c0, count,
                                                  log_sigma0 if estimate_sigma else
                                                  np.log(sigma_e)]])
    lbx, ubx = np.full(m, -np.inf), np.full(m, np.inf)
    if structure == "diagonal":
        off = _off_diagonal_mask(n)
        lbx[off] = ubx[off] = 0.0
    x0 = np.zeros(m)
    if estimate_sigma:
        lbx, ubx, x0 = (np.append(lbx, -np.inf), np.append(ubx, np.inf),
                        np.append(x0, log_sigma0))
    sol = solver(x0=x0, p=p, lbx=lbx, ubx=ubx)
    status = solver.stats()["return_status"]
    x = np.array(sol["x"]).ravel()
    # IPOPT holds fixed variables only to its tolerance (e.g. 1e-44): make them exact.
    fixed = lbx == ubx
    x[fixed] = lbx[fixed]
    if not solver.stats()["success"]:
        raise EstimationError(f"IPOPT did not converge ({status})")
    return x[:m], (x[m] if estimate_sigma else None), {"ipopt_status": status}


def force_estimate(gen: GeneratedModel, record: Record, est: Estimate) -> dict:
    """Ŵ[k] = Y⁻¹(ξ − Xκ̂) (eq. 6.31) and τ̂_E = σ_E Ŵ/√Δ for k = 2…N−1."""
    r = chunked_call(gen, "whitened_residual", _regression_columns(record),
                     {"kappa": est.kappa, "dt": record.dt, "theta": gen.theta_nominal},
                     reduce=False)["r"]
    W_hat = r / est.sigma_e
    return {"W_hat": W_hat, "tau_E_hat": est.sigma_e * W_hat / np.sqrt(record.dt)}


def force_accuracy(W_hat: np.ndarray, W_true: np.ndarray) -> dict:
    """RMS(Ŵ − W) and the per-joint correlation of Ŵ with W."""
    err = W_hat - W_true
    corr = [float(np.corrcoef(W_hat[j], W_true[j])[0, 1]) for j in range(W_hat.shape[0])]
    return {"rms_error": float(np.sqrt(np.mean(err**2))), "correlation": corr}
