"""τ_ext online: at each t, the estimate from the data up to t + lag (a fixed-lag smoother over
the force EKF's run; lag 0 is the filter), its σ, and contact from its χ² test. What a 1 kHz
controller can have: a lag of a few samples buys most of what the full smoother knows.

Numerics only: the filter's run comes in as arrays (:func:`runtime.force.ekf.run_filter` with
``keep``).
"""

from __future__ import annotations

import re

import numpy as np

from itogen.runtime.core.errors import ItogenError
from itogen.runtime.force.bands import chi2_contact
from itogen.runtime.force.scores import scores
from itogen.runtime.force.smoother import fixed_lag

#: The lag ``itogen force`` reports online [s] unless ``--lag`` says otherwise.
LAG_S = 0.02
#: The lags [s] whose errors against a record's truth the JSON and the figure give (beside the
#: full smoother).
LAGS_S = (0.0, 0.005, 0.01, 0.02, 0.05)

_DURATION = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(ms|s)?\s*$")


def parse_lag(text: str) -> float:
    """A lag [s] from ``20ms``, ``0.02s``, ``0.02`` (seconds) or ``0``; anything else, or a
    negative lag, is refused in one line."""
    match = _DURATION.match(str(text))
    if match is None:
        raise ItogenError.naming(f"{{lag}} is a duration ≥ 0 such as 20ms, 0.02s or 0, not "
                                 f"{text!r}")
    value = float(match.group(1))
    return value / 1000 if match.group(2) == "ms" else value


def lag_samples(lag_s: float, dt: float) -> int:
    """The lag in whole samples (rounded: 20 ms at 1 kHz is 20)."""
    return int(round(lag_s / dt + 1e-9))


def online_estimate(run: dict, n: int, lag: int):
    """(τ̂_ext, its covariance) at each sample from the data up to ``lag`` samples later."""
    kept = run["kept"]
    if lag == 0:
        return run["tau_ext"], run["cov"]
    x, P = fixed_lag(kept["x_post"], kept["P_post"], kept["x_next"], kept["P_next"],
                     kept["Phi"], lag)
    return x[:, 2 * n:], P[:, 2 * n:, 2 * n:]


def lag_errors(run: dict, n: int, dt: float, truth, settled, columns, known) -> list[dict]:
    """Against the record's truth, at each of :data:`LAGS_S` and the full smoother: the RMS
    error in contact relative to the truth's RMS there, the RMS false torque in free motion and
    the 2σ cover. ``known``: the estimates already made, lag [s] (None: the full smoother) →
    (τ̂, σ), not made again; ``columns(τ̂, cov)``: the others' (τ̂, cov) as force.csv's columns
    would show them (the floor added, a contact link's force as joint torques, the σ
    narrowed), as for those."""
    rows = []
    for lag_s in (*LAGS_S, None):
        if lag_s in known:
            tau, sigma = known[lag_s]
        else:
            tau, cov = columns(*online_estimate(run, n, lag_samples(lag_s, dt)))
            sigma = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
        rows.append({"lag_s": lag_s, **scores(tau[settled], sigma[settled], truth[settled])})
    return rows


def online_columns(gen, rec, settings: dict):
    """force.csv's online columns (τ̂, σ, contact) of the record ``rec`` at fixed ``settings``
    (:func:`runtime.force.levels.observer_settings`: the levels, lag, floor, σ scale and α of a
    force JSON), by the filter's run and the backward recursion over the lag: what the streaming
    observer and the C program are checked against."""
    from itogen.runtime.force.ekf import run_filter

    step, options = gen.fast("force_observer_step"), {
        "dt": settings["dt"], "theta": gen.theta_nominal, "levels": settings["levels"],
        "coulomb": settings["coulomb"], "keep": True}
    if settings.get("modes") is None:
        run = run_filter(step, rec.q, rec.tau, **options)
    else:
        from itogen.runtime.force.imm import run_imm
        from itogen.runtime.force.imm_c import step_halves

        run = run_imm(step, rec.q, rec.tau, modes=settings["modes"], halves=step_halves(gen),
                      **options)
    tau, cov = online_estimate(run, gen.n, settings["lag"])
    cov = cov + np.diag(np.asarray(settings["floor"], float) ** 2)
    contact = chi2_contact(tau, cov, alpha=settings["alpha"],
                           dead_zone=settings.get("dead_zone"))[0]
    scale = 1.0 if settings.get("scale") is None else settings["scale"]
    return tau, scale * np.sqrt(np.diagonal(cov, axis1=1, axis2=2)), contact
