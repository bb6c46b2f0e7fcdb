"""The ``itogen identify`` job: a robot's base parameters from its own record, by IDIM-WLS, by
the physically consistent fit, or by maximum likelihood through the force EKF, each with its σ,
and the torque they predict on a validation record beside the URDF's."""

from __future__ import annotations

import time

import numpy as np

from itogen.runtime.core.errors import ItogenError
from itogen.runtime.identification.least_squares import (
    WEIGHTS,
    filtered,
    scaled_condition,
    solve_consistent,
    wls,
)
from itogen.runtime.identification.model import IdentificationModel
from itogen.runtime.identification.result import (
    Identified,
    prediction_error,
    validation_series,
)

METHODS = ("ml", "consistent", "wls")
#: Without ``--validate``, this share of the record's end is held out to validate on.
HOLD_OUT = 0.25
#: A base parameter whose column of the record's (column-scaled) W_b lies within this
#: relative distance of the others' span is not excited by the record.
EXCITED_TOL = 1e-6
#: A record whose every joint moves less than this [rad or m] is still.
STILL = 1e-3


def unexcited(model: IdentificationModel, W_b: np.ndarray) -> list[int]:
    """The base parameters (indices) the record's W_b does not excite: pivoted by column
    norm, a column within :data:`EXCITED_TOL` of the span of those kept before it."""
    from itogen.symbolic.identification.base_parameters import base_parameters

    names = [f"b{k}" for k in range(W_b.shape[1])]
    norms = np.linalg.norm(W_b, axis=0)
    A = W_b / np.where(norms > 0, norms, 1.0)
    if A.shape[0] < A.shape[1]:
        return list(range(W_b.shape[1]))
    found = base_parameters(A, names, tol=EXCITED_TOL)
    return sorted(set(found.dependent) | set(found.unidentifiable))


#: Contact seen in the residual: the WLS residual of each joint averaged over
#: :data:`CONTACT_WINDOW_S`, in units of that average's own robust spread (1.4826 MAD over the
#: record, so that the residual's correlation in time counts), beyond :data:`CONTACT_LEVEL`
#: on some joint for at least the window.
CONTACT_WINDOW_S, CONTACT_LEVEL = 0.05, 6.0


def residual_spans(model: IdentificationModel, rec) -> list[list[float]]:
    """[start, end] times [s] where the record's torques leave the model's fit by far more
    than its noise, for longer than :data:`CONTACT_WINDOW_S`: contact, or a torque the model
    does not know of."""
    from itogen.runtime.force.run import intervals

    F = filtered(rec.t, rec.q, rec.tau, rec.dt)
    W_b = model.stacked(F.q, F.qd, F.qdd)[:, list(model.base.independent)]
    beta = np.linalg.lstsq(W_b, F.tau.reshape(-1), rcond=None)[0]
    e = (F.tau.reshape(-1) - W_b @ beta).reshape(-1, model.n)
    width = max(1, int(round(CONTACT_WINDOW_S / rec.dt)))
    kernel = np.ones(width) / width
    mean = np.column_stack([np.convolve(e[:, j], kernel, mode="same")
                            for j in range(model.n)])
    spread = 1.4826 * np.median(np.abs(mean - np.median(mean, axis=0)), axis=0)
    far = np.abs(mean - np.median(mean, axis=0)) > CONTACT_LEVEL * np.maximum(
        spread, 1e-12 * max(spread.max(), 1e-300))
    spans = intervals(np.any(far, axis=1), F.t)
    return [s for s in spans if s[1] - s[0] >= CONTACT_WINDOW_S - rec.dt / 2]


def split(rec, validation):
    """(fit record, validation record, how the validation was chosen)."""
    if validation is not None:
        return rec, validation, "the --validate record"
    from itogen.runtime.force.record import ForceRecord

    cut = int(round(len(rec.t) * (1 - HOLD_OUT)))

    def part(s):
        return ForceRecord(t=rec.t[s], q=rec.q[s], tau=rec.tau[s], dt=rec.dt,
                           tau_ext=None if rec.tau_ext is None else rec.tau_ext[s])

    return (part(slice(0, cut)), part(slice(cut, None)),
            f"the record's last {HOLD_OUT:.0%} (held out: t ≥ {rec.t[cut]:g} s)")


#: The samples ``ml``'s likelihood reads at most, in :data:`ML_WINDOWS` windows spread evenly
#: over a longer record (each filtered from its own start): its cost is linear in them, and a
#: 30 s record of a 7-joint arm would take ~10 minutes whole (measured: 200–270 s for 10 s).
ML_SAMPLES, ML_WINDOWS = 12_000, 4


def likelihood_windows(samples: int) -> list[slice]:
    """The slices ``ml`` sums its likelihood over: the whole record up to
    :data:`ML_SAMPLES`, else :data:`ML_WINDOWS` windows from the start to the end."""
    from itogen.runtime.force.run import fit_windows

    return fit_windows(samples, total=ML_SAMPLES, count=ML_WINDOWS)


#: The share of a joint's samples near rest above which ``identify`` says it may stick.
NEAR_REST = 0.01


def _sticking(model, F) -> list[str]:
    """A note per joint that spends more than :data:`NEAR_REST` of the record within v_ε of
    rest: there dry friction may hold it (stick), which f_c tanh(q̇/v_ε), a function of q̇
    alone, does not fit."""
    from itogen.symbolic.dynamics.regressor import V_EPS

    share = np.mean(np.abs(F.qd) < V_EPS, axis=0)
    return [f"{joint}: {s:.1%} of the samples within v_ε = {V_EPS:g} of rest; where the joint "
            "sticks, no function of q̇ alone (f_c tanh(q̇/v_ε)) fits its friction"
            for joint, s in zip(model.joints, share, strict=True) if s > NEAR_REST]


def _full_base(model, beta_fit, fitted, prior_base):
    beta = prior_base.copy()
    beta[fitted] = beta_fit
    return beta


def offset_columns(model: IdentificationModel) -> list[int]:
    """The friction offsets f_o's columns of the standard parameters p, one per joint."""
    return [model.inertial + 3 * j + 2 for j in range(model.n)]


def identify(model: IdentificationModel, rec, validation=None, *, method: str = "ml",
             filter_model=None, payload: str | None = None, offsets: bool = False,
             progress=None) -> Identified:
    """Identify ``model``'s parameters from the force record ``rec`` (t, q, τ); the module's
    docstring names the methods. ``filter_model`` (a
    :class:`~runtime.identification.likelihood.FilterModel`) is needed by ``ml``.

    ``offsets``: fit the friction offsets f_o as well. By default they are held at the URDF's
    values (0: a URDF cannot hold them). Over a record's postures a constant torque is nearly
    collinear with the slowly varying part of g(q), and a fitted f_o takes up some of g's: the
    identified URDF, which carries g but not f_o, then predicts a torque the fit did not
    (measured on UR5: f_o 0.23 N·m on the shoulder, with g off by −0.22 N·m there)."""
    if method not in METHODS:
        raise ItogenError.naming(f"{{method}} must be one of {', '.join(METHODS)}, not "
                                 f"{method!r}")
    clock = time.perf_counter()
    fit_rec, val_rec, how = split(rec, validation)
    F, V = (filtered(r.t, r.q, r.tau, r.dt) for r in (fit_rec, val_rec))
    n, base = model.n, model.base
    W = model.stacked(F.q, F.qd, F.qdd)
    columns = list(base.independent)
    prior_base = base.base_of(model.prior)
    if payload is not None:
        from itogen.runtime.identification.payload import identify_payload

        return identify_payload(model, payload, F, V, W, method=method, how=how,
                                filter_model=filter_model, fit_rec=fit_rec, clock=clock)
    W_b = W[:, columns]
    hidden = unexcited(model, W_b)
    fixed = [] if offsets else offset_columns(model)      # standard columns held
    held = sorted(set(hidden) | {k for k, c in enumerate(columns) if c in fixed})
    fitted = [k for k in range(base.count) if k not in held]
    y = F.tau.reshape(-1) - W_b[:, held] @ prior_base[held]
    ls = wls(W_b[:, fitted], y, n)
    notes = _sticking(model, F)
    if hidden:
        notes.append("not excited by the record, kept at the URDF's values: "
                     + "; ".join(base.names[k] for k in hidden))
    if fixed:
        notes.append("friction offsets f_o held at the URDF's (0; a URDF cannot hold them; "
                     "--fit-offsets fits them, into identify.json only)")
    cov = np.zeros((base.count, base.count))       # 0 where a method gives no σ
    if method == "wls":
        beta = _full_base(model, ls.beta, fitted, prior_base)
        p = base.standard_of(beta, model.prior)
        cov[np.ix_(fitted, fitted)] = ls.cov
        extra = {"residual_sigma_Nm": ls.sigma_joint.tolist()}
    else:
        weights = np.tile(1 / ls.sigma_joint, len(F.t))
        Ww, yw = W * weights[:, None], F.tau.reshape(-1) * weights
        tried, best, start = [], None, None
        for lam in WEIGHTS:
            p_lam, start = solve_consistent(Ww, yw, model.prior, model.inertial,
                                            weight=lam * len(F.t), start=start,
                                            fixed={k: model.prior[k] for k in fixed})
            err = prediction_error(model, V, p_lam)["relative_overall"]
            tried.append({"weight": lam, "validation_relative_error": err})
            if best is None or err < best[0]:
                best = (err, lam, p_lam, start)
        _, lam, p, x_best = best
        extra = {"prior_weight": lam, "prior_weights_tried": tried,
                 "residual_sigma_Nm": ls.sigma_joint.tolist()}
        if method == "consistent":
            cov[np.ix_(fitted, fitted)] = ls.cov
            notes.append("σ: the data term's CRLB (W_bᵀ Σ⁻¹ W_b)⁻¹ at the fit; the prior "
                         "narrows it further")
        else:
            p, extra_ml, cov = _maximum_likelihood(model, filter_model, fit_rec, p, lam,
                                                   fitted, fixed, progress)
            extra.update(extra_ml)
    beta = base.base_of(p)
    estimated = np.diag(cov) > 0
    sigma = [float(np.sqrt(v)) if e else None for v, e in zip(np.diag(cov), estimated,
                                                                strict=True)]
    summary = {"method": method, "validation": how, "samples_fit": int(len(fit_rec.t)),
               "samples_validation": int(len(val_rec.t)),
               "condition_number": ls.condition,
               "condition_number_unweighted": scaled_condition(W_b[:, fitted]),
               "unexcited": [base.names[k] for k in hidden], "notes": notes, **extra}
    result = Identified(method=method, p=p, base=beta, base_sigma=sigma, summary=summary)
    result.validation = {"input_urdf": prediction_error(model, V, model.prior),
                         "identified": prediction_error(model, V, p)}
    result.summary["time_s"] = time.perf_counter() - clock
    result.series = validation_series(model, V, p, cov)
    return result


def _maximum_likelihood(model, fm, rec, p_start, lam, fitted, fixed, progress):
    """``ml``: the likelihood's Gauss–Newton from the consistent fit, each step a consistent
    least squares with the same prior weight, the standard columns ``fixed`` held; the base
    parameters' covariance from the CRLB."""
    from itogen.runtime.force.run import fit_windows
    from itogen.runtime.identification.likelihood import crlb, maximum_likelihood

    if fm is None:
        raise ValueError("the ml method needs the arm's filter model")
    P, inertial = len(model.prior), model.inertial
    free = np.array([k for k in range(P) if k not in fixed])

    def solve(A, b, p):
        Wfull = np.zeros((A.shape[0], P))
        Wfull[:, free] = A
        return solve_consistent(Wfull, b, model.prior, inertial, weight=lam * len(rec.t),
                                fixed={k: p[k] for k in fixed})[0]

    def valid(p):
        from itogen.runtime.identification.urdf_parameters import real_bodies

        return not np.any(p[inertial:].reshape(-1, 3)[:, :2] < 0) and all(
            real_bodies(model, p))

    out = maximum_likelihood(fm, model.stacked, p_start, rec.q, rec.tau, rec.dt, free=free,
                             solve=solve, valid=valid, base=model.base,
                             windows=fit_windows(len(rec.t)),
                             likelihood_windows=likelihood_windows(len(rec.t)),
                             progress=progress)
    columns = list(model.base.independent)
    position = {k: i for i, k in enumerate(free)}
    seen = [c for c in (columns[k] for k in fitted) if c in position]
    fisher = crlb(out["A"], [position[c] for c in seen])
    index = [columns.index(c) for c in seen]              # base parameter of each seen column
    cov = np.zeros((model.base.count, model.base.count))
    cov[np.ix_(index, index)] = fisher
    lv = out["levels"]
    extra = {"noise_levels": lv.as_dict(), "noise_levels_log_std": {
        k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in out["log_std"].items()},
        "negative_log_likelihood": out["history"], "iterations": out["iterations"],
        "step_lengths": out["steps"],
        "scoring_steps": out["scoring_steps"], "cost": out["cost"]}
    return out["p"], extra, cov
