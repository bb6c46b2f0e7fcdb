"""Accuracy of the slave-gain estimates (thesis §6.7): the analytic asymptotic CRLB
of (6.49–6.55) and Monte Carlo over independent records."""

from __future__ import annotations

import json
from functools import partial

import numpy as np
import scipy.linalg

from itogen.runtime.core.campaign import model_reference, run_campaign, worker_model
from itogen.runtime.core.loader import GeneratedModel
from itogen.runtime.core.memo import Memo
from itogen.runtime.core.records import Master, master_motion, refuse_non_finite, simulate_record
from itogen.runtime.core.scenario import Scenario
from itogen.runtime.estimation.estimate import EstimationError, estimate


def error_model(gen: GeneratedModel, scenario: Scenario, q0=None):
    """A, G of the linearised LTI error model (6.44) with the master at rest at ``q0``
    (default: the master's offset, the thesis's limiting position q_m*)."""
    d = scenario.data
    n = gen.n
    q0 = np.asarray(d["master"]["offset"] if q0 is None else q0, float)
    Kp, Kd = (np.array(d["gains"][k]) for k in ("Kp", "Kd"))
    out = gen.slave_error_model(qm=q0, qm_dot=np.zeros(n), Kp=Kp, Kd=Kd, dt=d["dt"],
                                sigma_e=d["sigma_e"], theta=gen.theta_nominal)
    return np.array(out["A"]), np.array(out["G"])


def spectral_radius(A: np.ndarray) -> float:
    """max |λ(A)|: the error model δ[n+1] = A δ[n] + G W (6.45) is stable iff it is < 1."""
    return float(np.abs(np.linalg.eigvals(A)).max())


def stationary_covariance(A: np.ndarray, G: np.ndarray):
    """lim C_q[n] of (6.54): C = A C Aᵀ + G Gᵀ (discrete Lyapunov); ``None`` when the spectral
    radius is ≥ 1 (no limit exists: C_q[n] grows without bound)."""
    if spectral_radius(A) >= 1:
        return None
    return scipy.linalg.solve_discrete_lyapunov(A, G @ G.T)


def transient_covariance(A: np.ndarray, G: np.ndarray, steps: int) -> np.ndarray:
    """C_q[steps] = Σ_{k<steps} A^k G Gᵀ (A^k)ᵀ of (6.54) from δq[0] = 0, by doubling
    (S(2m) = S(m) + A^m S(m) (A^m)ᵀ, S(m+1) = G Gᵀ + A S(m) Aᵀ): exists whatever A's radius."""
    GG = G @ G.T
    S, P = np.zeros_like(GG), np.eye(A.shape[0])      # S(m), A^m for m = 0
    for bit in bin(int(steps))[2:]:
        S, P = S + P @ S @ P.T, P @ P                 # m → 2m
        if bit == "1":
            S, P = GG + A @ S @ A.T, A @ P            # m → m + 1
    return S


def noise_to_signal(C_q, signal: float) -> float | None:
    """The limiting noise-to-signal ratio of §6.7.2, E‖δq_s(∞)‖² / ‖q_m(∞)‖².

    ``C_q``: the limiting covariance of δ = [δq_s; δq̇_s] (2n × 2n; None when it does not
    exist), whose position block's trace is E‖δq_s(∞)‖² [rad²]; ``signal``: ‖q_m(∞)‖² [rad²].
    ``None`` when C_q is None or the signal is 0 (the ratio is then not finite)."""
    if C_q is None or signal == 0:
        return None
    n = np.shape(C_q)[0] // 2
    return float(np.trace(np.asarray(C_q)[:n, :n])) / float(signal)


def loglog_slope(lengths, values) -> np.ndarray:
    """Least-squares slope of log10(values) against log10(lengths), per column of ``values``
    (rows: lengths): −½ for a standard deviation ∝ 1/√N."""
    x = np.log10(np.asarray(lengths, float))
    y = np.log10(np.asarray(values, float).reshape(len(x), -1))
    return np.polyfit(x, y, 1)[0]


def off_diagonal(kappa, crlb, n: int) -> dict:
    """The off-diagonal gains of κ = [vec Kp; vec Kd] (column-major), their CRLB standard
    deviations and how many of those they lie from zero."""
    diag = np.eye(n, dtype=bool).ravel(order="F")
    index = np.flatnonzero(~np.concatenate([diag, diag]))
    value = np.asarray(kappa)[index]
    std = np.sqrt(np.diag(crlb))[index]
    return {"index": index, "value": value, "crlb_std": std, "over_crlb_std": value / std}


def analytic_crlb(gen: GeneratedModel, scenario: Scenario, samples: int) -> dict:
    """CRLB of κ from the linearised LTI error model at the master's mean position at rest,
    as the thesis does (6.49–6.55).

    δ[n+1] = A δ[n] + G W with A, G of (6.44); the stationary covariance C_q solves
    C_q = A C_q Aᵀ + G Gᵀ (discrete Lyapunov). The whitened regressor of κ is −√Δ M_m (δᵀ ⊗ I),
    so J ≈ N Δ (C_q ⊗ M_mᵀ M_m) / σ_E² and CRLB = J⁻¹ (independent of σ_E). The bound is
    ``None`` when the spectral radius of A is ≥ 1: there is no stationary covariance and
    (6.55) does not apply.
    """
    d = scenario.data
    dt, sigma = d["dt"], d["sigma_e"]
    A, G = error_model(gen, scenario)
    radius = spectral_radius(A)
    C_q = stationary_covariance(A, G)
    if C_q is None:
        return {"crlb": None, "spectral_radius": radius}
    q0 = np.asarray(d["master"]["offset"], float)
    M = np.array(gen.M(q0, gen.theta_nominal))
    J = samples * dt * np.kron(C_q, M.T @ M) / sigma**2
    return {"crlb": np.linalg.inv(J), "spectral_radius": radius}


def trial_result(seed: int, *, model: tuple[str, str], data: dict, source: str, samples: int,
                 method: str, sigma_e: float | None, base_seed: int = 0,
                 master: Master | None = None) -> dict:
    """One Monte Carlo record (plain-data arguments, so it runs on any worker): its estimate
    κ̂ and the diagonal of its CRLB. A record that cannot be estimated from (its slave
    diverged, its information matrix is singular) raises, naming the trial. ``master``: the
    records' :func:`~runtime.core.records.master_motion`, which the client computes once."""
    gen = worker_model(model)
    record = simulate_record(gen, Scenario(data=data, source=source), samples=samples,
                             seed=seed, master=master)
    trial = f"Monte Carlo trial {seed - base_seed} (seed {seed})"
    refuse_non_finite(record, trial)
    try:
        est = estimate(gen, record, method=method, sigma_e=sigma_e)
    except EstimationError as exc:
        raise EstimationError(f"{trial}: {exc}") from None
    return {"kappa": est.kappa, "crlb": np.diag(est.crlb).copy()}


def monte_carlo(gen: GeneratedModel, scenario: Scenario, *, trials: int, samples: int,
                method: str = "ls", base_seed: int = 1000, sigma_e: float | None = None,
                progress: bool = True, executor: str = "auto",
                chunk_size: int | None = None, scheduler: str | None = None,
                workers: int | None = None, checkpoint=None, resume: bool = False,
                memo: Memo | None = None) -> dict:
    """Estimate from ``trials`` independent records; compare the spread with the CRLB.

    Each record's error is measured in its own CRLB standard deviation (the observed
    σ_E² J₀⁻¹ of that record): ``bias_over_crlb_std`` is the mean of these standardised errors
    and ``var_over_crlb`` their variance (1 for an efficient estimator). Per record, not
    against the mean CRLB, because the information of a lightly damped or slightly unstable
    slave varies strongly from record to record (the mean of J₀⁻¹ is then not the variance);
    ``var_over_mean_crlb`` gives the other ratio too. Record k has seed ``base_seed + k``; the
    records run as a campaign (:func:`runtime.core.campaign.run_campaign`, whose options the last
    keywords are), bit-identical whatever its executor. ``memo``: the run's
    :class:`~runtime.core.memo.Memo`, where the same records estimated earlier in the run
    are taken from (a report section takes its check's; the result is deterministic in them)
    and these are kept, unless a ``checkpoint`` is asked for.
    """
    d = scenario.data
    truth = np.concatenate([np.array(d["gains"]["Kp"]).ravel(order="F"),
                            np.array(d["gains"]["Kd"]).ravel(order="F")])
    model = model_reference(gen)
    samples = int(samples)
    key = json.dumps({"job": "monte_carlo", "scenario": d, "model": model, "samples": samples,
                      "method": method, "sigma_e": sigma_e}, sort_keys=True)
    seeds = [int(base_seed) + k for k in range(trials)]

    def compute() -> dict:
        # The records share their master: computed here once, carried by the task.
        task = partial(trial_result, model=model, data=d, source=scenario.source,
                       samples=samples, method=method, sigma_e=sigma_e,
                       base_seed=int(base_seed), master=master_motion(gen, scenario, samples))
        per_trial = run_campaign(task, seeds, task_key=key,
                                 chunk_size=chunk_size, executor=executor, scheduler=scheduler,
                                 workers=workers, checkpoint=checkpoint, resume=resume,
                                 progress=progress, label=f"monte carlo ({samples} samples)")
        return _summary(per_trial, truth, samples)

    if memo is None or checkpoint is not None:
        return compute()
    return memo.get(("monte_carlo", key, tuple(seeds)), compute)


def _summary(per_trial: list[dict], truth: np.ndarray, samples: int) -> dict:
    """:func:`monte_carlo`'s result from its records' estimates and CRLBs."""
    trials = len(per_trial)
    kappas = np.array([r["kappa"] for r in per_trial])
    crlbs = np.array([r["crlb"] for r in per_trial])
    z = (kappas - truth) / np.sqrt(crlbs)     # each record's error in its own CRLB std
    crlb = crlbs.mean(axis=0)
    return {
        "trials": trials, "samples": samples, "kappa": kappas, "truth": truth,
        "crlb_var": crlb,
        "bias_over_crlb_std": z.mean(axis=0),
        "var_over_crlb": z.var(axis=0, ddof=1),
        "var_over_mean_crlb": kappas.var(axis=0, ddof=1) / crlb,
        # Sampling spread of var/CRLB for Gaussian estimates: √(2/(M−1)).
        "var_ratio_std": float(np.sqrt(2 / (trials - 1))),
    }
