"""The ``itogen estimate`` and ``simulate-slave`` jobs: records in, JSON summary out."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.loader import load
from itogen.runtime.core.records import (
    DataError,
    Record,
    read_record,
    refuse_non_finite,
    simulate_record,
    write_csv,
)
from itogen.runtime.core.scenario import Scenario, load_scenario
from itogen.runtime.estimation.accuracy import monte_carlo
from itogen.runtime.estimation.estimate import (
    Estimate,
    check_sigma_e,
    estimate,
    force_accuracy,
    force_estimate,
)


def _matrix(a) -> list:
    """A JSON matrix; NaN (an entry fixed, not estimated) as null."""
    a = np.asarray(a, dtype=float)
    return np.where(np.isnan(a), None, a).tolist()


def summary(est: Estimate, record, force: dict | None, mc: dict | None) -> dict:
    """The ``--json`` document of ``itogen estimate`` (issue schema)."""
    sp, sd = est.crlb_std()
    truth = record.truth
    return {
        "method": est.method, "samples": int(record.samples), "dt": float(record.dt),
        "Kp": _matrix(est.Kp), "Kd": _matrix(est.Kd),
        "crlb_std": {"Kp": _matrix(sp), "Kd": _matrix(sd)},
        "sigma_e": est.sigma_e, "sigma_e_estimated": est.sigma_e_estimated,
        "force": force,
        "truth": None if truth is None else {"Kp": _matrix(truth["Kp"]),
                                             "Kd": _matrix(truth["Kd"])},
        "monte_carlo": None if mc is None else {
            "trials": mc["trials"], "samples": mc["samples"],
            "bias_over_crlb_std": mc["bias_over_crlb_std"].tolist(),
            "var_over_crlb": mc["var_over_crlb"].tolist(),
            "var_ratio_std": mc["var_ratio_std"]},
    }


def run_estimate(*, scenario: str | None = None, data: str | Record | None = None,
                 model: str | None = None, samples: int | None = None, method: str = "ls",
                 sigma_e: float | None = None, structure: str = "full", trials: int = 0,
                 out: str | None = None, seed: int = 0, progress: bool = True,
                 campaign: dict | None = None) -> dict:
    """Simulate (``scenario``) or read (``data``: a file, or a record already read) a record,
    estimate, summarise.

    ``campaign``: :func:`runtime.core.campaign.run_campaign` options of the ``trials`` Monte Carlo
    records (default: local processes)."""
    check_sigma_e(sigma_e)                  # before a record is simulated or read
    if samples is not None and samples < 3:
        raise ItogenError.naming(f"{{samples}} must be at least 3 (a record's length), not "
                                 f"{samples}")
    if data is not None:
        record = data if isinstance(data, Record) else read_record(data)   # before any load
        gen = load(model or "phantom_omni")
        if record.n != gen.n:
            raise DataError(f"{record.source}: {record.n} joints but model {gen.name} has "
                            f"{gen.n}")
    else:
        sc = (scenario if isinstance(scenario, Scenario)
              else load_scenario(scenario or "ch6", kind="ch6"))
        gen = load(model or sc.data["model"])
        record = simulate_record(gen, sc, samples=samples, seed=seed)
        refuse_non_finite(record, f"scenario {sc.name}, seed {seed}")
    est = estimate(gen, record, method=method, sigma_e=sigma_e, structure=structure)
    W_hat = force_estimate(gen, record, est)["W_hat"]
    force = (force_accuracy(W_hat, record.truth["W"][:, 2:]) if record.truth is not None
             else None)
    mc = None
    if trials:
        mc = monte_carlo(gen, sc, trials=trials, samples=record.samples, method=method,
                         sigma_e=sigma_e, progress=progress, **(campaign or {}))
    result = summary(est, record, force, mc)
    if out:
        from itogen.runtime.estimation.plots import plot_master_slave

        folder = Path(out)
        folder.mkdir(parents=True, exist_ok=True)
        np.savetxt(folder / "force_estimate.csv", np.column_stack(
            [np.arange(2, record.samples) * record.dt, W_hat.T, (est.sigma_e * W_hat
                                                                 / np.sqrt(record.dt)).T]),
            delimiter=",", comments="", fmt="%.17g",
            header="t," + ",".join(f"W_hat_{j + 1}" for j in range(record.n)) + ","
            + ",".join(f"tau_E_hat_{j + 1}" for j in range(record.n)))
        plot_master_slave(record, folder, "estimate", W_hat)
    return result


def run_simulate_slave(scenario: str, samples: int | None, out: str, seed: int = 0) -> Path:
    """Write a simulated master–slave record as CSV (or NPZ by extension); a record whose
    slave diverged (NaN or ±inf) is refused, not written."""
    sc = load_scenario(scenario, kind="ch6")
    gen = load(sc.data["model"])
    record = simulate_record(gen, sc, samples=samples, seed=seed)
    refuse_non_finite(record, f"scenario {sc.name}, seed {seed}", then=f"{out} not written")
    path = Path(out)
    if path.suffix == ".npz":
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, t=record.t, qm=record.qm.T, qs=record.qs.T, tau=record.tau.T)
        return path
    return write_csv(record, path)


def format_estimate(result: dict) -> str:
    """The terminal text of ``itogen estimate``: κ̂ ± CRLB std, σ_E, the force's accuracy."""
    lines = [f"{result['method']} estimate from {result['samples']} samples "
             f"(dt = {result['dt']:g} s)"]
    for key in ("Kp", "Kd"):
        est, std = result[key], result["crlb_std"][key]
        rows = ["  [" + ", ".join("0 (fixed)" if s is None else f"{v:.4g} ± {s:.2g}"
                                  for v, s in zip(r, sr)) + "]" for r, sr in zip(est, std)]
        lines.append(f"{key} (± CRLB std) =\n" + "\n".join(rows))
    lines.append(f"sigma_e = {result['sigma_e']:.4g}"
                 + (" (estimated)" if result["sigma_e_estimated"] else " (given)"))
    if result["force"]:
        lines.append(f"environment force: RMS(Ŵ − W) = {result['force']['rms_error']:.3g}, "
                     "correlation "
                     + ", ".join(f"{c:.5f}" for c in result["force"]["correlation"]))
    if result["monte_carlo"]:
        lines += _monte_carlo_lines(result["monte_carlo"], len(result["Kp"]))
    return "\n".join(lines)


def _monte_carlo_lines(mc: dict, n: int) -> list[str]:
    """Each gain's Monte Carlo bias and variance in CRLB units, with what efficiency means."""
    m = n * n
    bias, var = np.array(mc["bias_over_crlb_std"]), np.array(mc["var_over_crlb"])
    lines = [f"Monte Carlo over {mc['trials']} records of {mc['samples']} samples, each "
             "error in its record's CRLB std (efficient: bias 0 ± "
             f"{1 / np.sqrt(mc['trials']):.2g}, var/CRLB 1 ± {mc['var_ratio_std']:.2g}):"]
    for k, key in enumerate(("Kp", "Kd")):
        b = bias[k * m:(k + 1) * m].reshape(n, n, order="F")
        v = var[k * m:(k + 1) * m].reshape(n, n, order="F")
        lines.append(f"{key} bias/std, var/CRLB =\n" + "\n".join(
            "  [" + ", ".join(f"{x:+.2f}, {y:.2f}" for x, y in zip(rb, rv)) + "]"
            for rb, rv in zip(b, v)))
    return lines
