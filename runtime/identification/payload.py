"""``itogen identify --payload LINK``: only a payload rigidly attached to LINK (ten parameters,
in LINK's frame), the rest of the arm held at the URDF's values — the quick re-identification
after a tool change.

The payload's π_L (LINK's frame) adds to its body's π through the fixed pose (R, p) of LINK in
the body frame, linearly (the parallel-axis theorem of the spatial inertia):
m' = m, h' = R h + m p, I' = R I Rᵀ + [p]×[Rh]×ᵀ + [Rh]×[p]×ᵀ + m [p]×[p]×ᵀ, so the record's
regressor of the payload is W_body T with T that linear map.
"""

from __future__ import annotations

import time

import numpy as np

from itogen.runtime.core.errors import ItogenError
from itogen.runtime.identification.least_squares import scaled_condition, wls


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def moved(pi, R, p) -> np.ndarray:
    """π of a body given in a frame at (R, p) of the body frame, in the body frame."""
    m, h = pi[0], np.asarray(pi[1:4])
    xx, xy, yy, xz, yz, zz = pi[4:10]
    I = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    Rh = R @ h
    I2 = (R @ I @ R.T + _skew(p) @ _skew(Rh).T + _skew(Rh) @ _skew(p).T
          + m * _skew(p) @ _skew(p).T)
    return np.r_[m, Rh + m * np.asarray(p), I2[0, 0], I2[0, 1], I2[1, 1], I2[0, 2], I2[1, 2],
                 I2[2, 2]]


def placement(model, link: str) -> tuple[int, np.ndarray]:
    """(body index, T): LINK's body and the 10 × 10 map of its frame's π to the body's."""
    for b, body in enumerate(model.tree.bodies):
        for placed in body:
            if placed.link.name == link:
                R, p = np.asarray(placed.rotation, float), np.asarray(placed.translation, float)
                return b, np.column_stack([moved(e, R, p) for e in np.eye(10)])
    names = [placed.link.name for body in model.tree.bodies for placed in body]
    raise ItogenError.naming(f"{{payload}} {link!r} is not a link that moves; the robot's "
                             f"moving links: {', '.join(names)}")


def identify_payload(model, link: str, F, V, W, *, method: str, how: str, filter_model,
                     fit_rec, clock) -> object:
    """The payload's ten parameters by ``method`` from the filtered record F (W its stacked
    regressor); validated on V."""
    from itogen.runtime.identification.result import (
        Identified,
        prediction_error,
        validation_series,
    )
    from itogen.symbolic.identification.base_parameters import base_parameters
    from itogen.symbolic.identification.consistency import log_cholesky_of

    b, T = placement(model, link)
    n, cols = model.n, list(range(10 * b, 10 * b + 10))
    Wp = W[:, cols] @ T
    y = F.tau.reshape(-1) - W @ model.prior
    names = [f"payload.{f}" for f in ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy",
                                      "I_xz", "I_yz", "I_zz")]
    own = base_parameters(Wp, names)
    seen = list(own.independent)
    ls = wls(Wp[:, seen], y, n)
    sigma = [float(s) for s in np.sqrt(np.diag(ls.cov))]
    beta = ls.beta
    pi = own.standard_of(beta, np.zeros(10))
    notes = []
    if method != "wls":
        pi = _consistent_payload(Wp, y, ls, pi, len(F.t))
        beta = own.base_of(pi)
        if method == "ml":
            notes.append("--payload with ml: the likelihood is not run for a payload; this "
                         "is the consistent fit's payload")
    try:
        log_cholesky_of(pi)
        real = True
    except ValueError:
        real = False
    p = model.prior.copy()
    p[cols] += T @ pi
    summary = {"method": method, "payload": link, "validation": how,
               "samples_fit": int(len(fit_rec.t)), "condition_number": ls.condition,
               "condition_number_unweighted": scaled_condition(Wp[:, seen]),
               "payload_parameters": dict(zip(names, pi.tolist())),
               "payload_base": list(own.names), "payload_is_real_body": real,
               "unexcited": [names[k] for k in (*own.dependent, *own.unidentifiable)],
               "notes": notes, "residual_sigma_Nm": ls.sigma_joint.tolist()}
    result = Identified(method=method, p=p, base=model.base.base_of(p),
                        base_sigma=[None] * model.base.count, summary=summary)
    result.payload = {"names": list(own.names), "values": beta.tolist(), "sigma": sigma,
                      "link": link, "pi": pi}
    result.validation = {"input_urdf": prediction_error(model, V, model.prior),
                         "identified": prediction_error(model, V, p)}
    summary["time_s"] = time.perf_counter() - clock
    result.series = validation_series(model, V, p, np.zeros((model.base.count,) * 2))
    return result


def _consistent_payload(Wp, y, ls, pi_wls, samples: int) -> np.ndarray:
    """The payload as a real body: the log-Cholesky least squares, started at a small body
    (a hundredth of the fitted mass's size, at LINK's origin), a weak prior toward it."""
    import casadi as ca

    from itogen.symbolic.identification.consistent_fit import consistent_fit

    m = max(abs(pi_wls[0]), 1e-3)
    guess = np.r_[m, 0, 0, 0, 1e-4 * m, 0, 1e-4 * m, 0, 0, 1e-4 * m]
    w = np.tile(1 / ls.sigma_joint, len(y) // len(ls.sigma_joint))
    fit = consistent_fit(Wp * w[:, None], y * w, guess, np.zeros(0), sigma=1.0,
                         weight=1e-6 * samples)
    solver = ca.nlpsol("payload", "ipopt", fit.problem,
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
    x = np.array(solver(x0=fit.x0, p=fit.parameters)["x"]).ravel()
    return np.array(fit.standard(x)).ravel()
