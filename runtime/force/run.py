"""The ``itogen force`` job: τ_ext of one arm from a record of encoder positions and commanded
torques — the force EKF (online), the RTS smoother over it (offline), and the momentum observer
on the EKF's velocity and on low-passed encoder differences — each with its σ where it has one,
the noise levels given or estimated from the record, and contact found by a χ² test."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from itogen.runtime.core.errors import ItogenError, require_positive
from itogen.runtime.core.loader import load
from itogen.runtime.force.bag import is_bag, read_joint_state_bag
from itogen.runtime.force.bands import calibrated_bands, model_error_floor, narrowing
from itogen.runtime.force.contact_link import ContactLink, joint_torques, link_forces
from itogen.runtime.force.ekf import (
    NoiseLevels,
    estimate_noise,
    run_filter,
    smooth_with_covariance,
)
from itogen.runtime.force.imm import estimate_modes, run_imm
from itogen.runtime.force.imm_c import step_halves
from itogen.runtime.force.momentum import (
    TUNE_CUTOFF,
    TUNE_K_O,
    lowpass_difference,
    run_momentum_observer,
    tune_momentum_observers,
)
from itogen.runtime.force.online import (
    LAG_S,
    lag_errors,
    lag_samples,
    online_estimate,
)
from itogen.runtime.force.plots import plot_force, plot_lag
from itogen.runtime.force.record import ForceRecord, read_force_record
from itogen.runtime.force.result import ForceResult
from itogen.runtime.force.scores import ESTIMATORS, estimator_errors, ratios_to_mo

#: Where the noise fit starts, and how many samples it reads (the whole record beyond that
#: costs time and adds little: each evaluation runs the filter over them).
START = NoiseLevels(sigma_q=1e-4, sigma_w=1e-3, sigma_f=1.0)
#: Where a contact link's σ_m starts [N·m·s^-½]: a tenth of σ_f's start.
START_SIGMA_M = 0.1
FIT_SAMPLES = 4000
#: A longer record is fitted on this many windows of FIT_SAMPLES / FIT_WINDOWS samples, spread
#: evenly over it: a contact late in a long record still informs σ_f.
FIT_WINDOWS = 4


def spare_likelihoods(gen) -> tuple:
    """A ``force_filter_nll`` per core beyond the first, each with its own buffers, for the
    likelihood's windows on threads (none without compiled code)."""
    from itogen.runtime.core.threads import threads_available

    count = threads_available() - 1 if gen.compiled else 0
    return tuple(gen.fast("force_filter_nll", fresh=True) for _ in range(count))


def fit_windows(samples: int, *, total: int = FIT_SAMPLES,
                count: int = FIT_WINDOWS) -> list[slice]:
    """The slices of a record of ``samples`` that the noise fit reads: all of it up to
    ``total``, else ``count`` windows of ``total / count`` samples spread evenly from its start
    to its end."""
    if samples <= total:
        return [slice(0, samples)]
    length = total // count
    starts = np.linspace(0, samples - length, count).round().astype(int)
    return [slice(int(a), int(a) + length) for a in starts]
#: Errors against a record's truth are taken from this long after its start: the filters begin
#: knowing nothing of q̇ and τ_ext (measured on the double pendulum: the EKF's false force is
#: 0.037 N·m RMS over its first 0.5 s, 0.011 from 0.05 s on).
SETTLE_S = 0.1


def intervals(flags, t) -> list[list[float]]:
    """[start, end] times of each run of True."""
    edges = np.flatnonzero(np.diff(np.r_[0, flags.astype(int), 0]))
    return [[float(t[a]), float(t[b - 1])] for a, b in zip(edges[::2], edges[1::2])]


def check_options(*, sigma_q: float | None, K_O: float, cutoff: float, alpha: float,
                  lag: float = LAG_S) -> None:
    """Refuse, in one line, an option no estimate can run with (before any work)."""
    if not lag >= 0:
        raise ItogenError.naming(f"{{lag}} is a duration ≥ 0, not {lag:g} s")
    require_positive(sigma_q, "sigma_q", "rad")
    require_positive(K_O, "k_o", "1/s")
    require_positive(cutoff, "cutoff", "Hz")
    if not 0 < alpha < 1:
        raise ItogenError.naming(f"{{alpha}} is a false-alarm probability per sample, between 0 "
                                 f"and 1 (exclusive), not {alpha:g}")


def read_input(data, joints: list[str]) -> tuple[ForceRecord, dict | None]:
    """The record of ``data`` (a CSV, or a ROS 2 bag) for a robot of ``joints`` (q's order),
    and what was done to a bag's samples (None for a CSV)."""
    if Path(data).exists() and is_bag(Path(data)):
        return read_joint_state_bag(data, joints)
    return read_force_record(data, joints), None


def run_force(model: str, data, *, sigma_q: float | None = None, K_O: float = 25.0,
              cutoff: float = 20.0, alpha: float = 1e-3, link: tuple[str, str] | None = None,
              tune: bool = False, friction: bool = True, lag: float = LAG_S,
              contact: ContactLink | None = None, imm: bool = False) -> ForceResult:
    """Estimate τ_ext from the record ``data`` with the generated model folder ``model``.

    ``data``: a record's path, or ``(record, bag)`` as :func:`read_input` read it (a command
    reads it before generating the model's code).

    ``link``: ``(name, path of its serialized link_kinematics)`` adds the force at that link.
    ``tune`` (a record with its truth): the momentum observers at their best K_O and cutoff on
    that truth (:func:`tune_momentum_observers`) instead of ``K_O`` and ``cutoff``.
    ``friction``: take the joints' dry friction that the URDF declares (the manifest's
    ``coulomb_friction``) off the commanded torque in every estimate (False: leave it in, as
    part of τ_ext). ``lag`` [s]: the online estimate's, from the data up to t + lag (0: the
    EKF's), whose χ² test gives the ``contact`` column. ``contact``: the unknown is the force
    at that link's point (:mod:`runtime.force.contact_link`), its estimates turned into joint
    torques, its χ² test on the force. ``imm``: the filter of two modes, free and contact
    (:mod:`runtime.force.imm`), their levels fitted after the noise levels; the smoother and the
    online estimate run on its record (with a ``contact`` link too, its σ band and χ² test
    measured wrong: `itogen force` refuses the two together).
    Returns the summary (``levels``, ``contact``, ``errors`` when the record has the truth,
    ``timings_s``) and the arrays force.csv is written from (``series``)."""
    check_options(sigma_q=sigma_q, K_O=K_O, cutoff=cutoff, alpha=alpha, lag=lag)
    gen = load(model)
    joints = list(gen.manifest.get("joint_names") or [str(j + 1) for j in range(gen.n)])
    rec, bag = data if isinstance(data, tuple) else read_input(data, joints)
    if tune and rec.tau_ext is None:
        raise ItogenError.naming("{tune} needs a record with its truth (columns "
                                 "tau_ext_…); the record has none")
    theta, n, clock = gen.theta_nominal, gen.n, {}
    declared = gen.manifest.get("coulomb_friction")
    coulomb = np.asarray(declared, float) if friction and declared else None
    if contact is None:
        step, chunked, spares, extra = (gen.fast("force_observer_step"),
                                        gen.fast("force_filter_nll"), spare_likelihoods(gen), None)
    else:
        from itogen.runtime.core.threads import threads_available

        step, (chunked, *spares) = contact.steps(threads_available())
        extra = {"point": np.asarray(contact.point, float)}
    begin = time.perf_counter()
    fit = (("sigma_w", "sigma_f") if sigma_q is not None else ("sigma_q", "sigma_w", "sigma_f")
           ) + (("v_eps",) if coulomb is not None else ())
    start = NoiseLevels(sigma_q=sigma_q or START.sigma_q, sigma_w=START.sigma_w,
                        sigma_f=START.sigma_f)
    if contact is not None:      # f starts as τ_ext does; the model error torques from 0
        start = replace(start, sigma_f0=(START.sigma_f0,) * 3 + (0.0,) * n,
                        sigma_m=START_SIGMA_M)
        fit += ("sigma_m",)
    windows = fit_windows(len(rec.t))
    m = sum(w.stop - w.start for w in windows)
    found = estimate_noise(step, rec.q, rec.tau, dt=rec.dt, theta=theta, start=start, fit=fit,
                           coulomb=coulomb, chunked=chunked, windows=windows, spares=spares,
                           extra=extra)
    levels, clock["noise_fit_s"] = found["levels"], time.perf_counter() - begin
    modes = None
    if imm:
        begin = time.perf_counter()
        modes = fit_modes(step, gen, contact, rec, windows, theta=theta, levels=levels,
                          coulomb=coulomb, extra=extra)
        clock["modes_fit_s"] = time.perf_counter() - begin
    begin = time.perf_counter()
    if modes is None:
        run = run_filter(step, rec.q, rec.tau, dt=rec.dt, theta=theta, levels=levels,
                         coulomb=coulomb, keep=True, extra=extra)
    else:
        run = run_imm(step, rec.q, rec.tau, dt=rec.dt, theta=theta, levels=levels,
                      modes=modes["modes"], coulomb=coulomb, keep=True, extra=extra,
                      halves=None if contact is not None else step_halves(gen))
    clock["ekf_s"] = time.perf_counter() - begin
    begin = time.perf_counter()
    s_tau, _, s_cov = smooth_with_covariance(run, n)   # σ: from s_cov with its floor
    clock["smoother_s"] = time.perf_counter() - begin
    begin = time.perf_counter()
    o_tau, o_cov = online_estimate(run, n, lag_samples(lag, rec.dt))
    clock["online_s"] = time.perf_counter() - begin
    e_tau = run["tau_ext"]
    # the model's error in free motion, added to each band (the filter's own covariance
    # knows only the noise): what the χ² test, the σ columns and the link's force use. The
    # test of the joint torques is on the torque beyond what the declared dry friction can
    # hold: a joint that sticks holds up to f_c, which the model's smooth tanh does not know;
    # a contact link's test is on f
    dead = coulomb if contact is None else None
    floors, covs, flags, free = calibrated_bands(
        {"ekf": (e_tau, run["cov"]), "smoother": (s_tau, s_cov), "online": (o_tau, o_cov)},
        dt=rec.dt, alpha=alpha, part=slice(None) if contact is None else slice(0, 3),
        dead_zone=dead)
    convert = None
    if contact is not None:    # the estimates of f as external torques, Cov τ = J_cᵀ Σ_f J_c
        jacobians = contact.jacobians(run["q"])

        def convert(f, cov):
            return joint_torques(f, cov, jacobians)

    def banded(tau, cov, floor):      # an estimate (floor added) as the σ columns show it
        # its σ narrowed where its band is wider than its error in free motion (the samples
        # the test found free), S Σ S; a contact link's as joint torques, with their own floor:
        # what J_cᵀ f̂ shows in free motion beyond its band (Σ_f's shape, not only its size,
        # can be off)
        scale = narrowing(tau, cov, free, floor=floor)
        cov = cov * np.outer(scale, scale)
        if convert is None:
            return tau, cov, scale, None
        tau, cov = convert(tau, cov)
        own = model_error_floor(tau, cov, free) if free is not None else np.zeros(n)
        return tau, cov + np.diag(own ** 2), scale, own

    def columns(tau, cov):            # another lag's estimate, banded as these were
        floor = model_error_floor(tau, cov, free)
        return banded(tau, cov + np.diag(floor ** 2), floor)[:2]

    names = ("ekf", "smoother", "online")
    bands = {name: banded(tau, covs[name], floors[name])
             for name, tau in zip(names, (e_tau, s_tau, o_tau))}
    force = None if contact is None else (      # f at the point, its σ narrowed
        o_tau[:, :3], (bands["online"][2] * np.sqrt(np.diagonal(
            covs["online"], axis1=1, axis2=2)))[:, :3])
    (e_tau, e_cov), (s_tau, s_cov), (o_tau, o_cov) = (bands[name][:2] for name in names)
    scales = {name: bands[name][2] for name in names}
    torque_floors = {name: bands[name][3] for name in names}
    e_sigma, s_sigma, o_sigma = (np.sqrt(np.diagonal(c, axis1=1, axis2=2))
                                 for c in (e_cov, s_cov, o_cov))

    mo_step, p_of = gen.fast("momentum_observer_step"), gen.fast("momentum")
    begin = time.perf_counter()
    settled = rec.t >= rec.t[0] + SETTLE_S
    tuned = None
    if tune:                  # the grid's best replaces the given K_O and cutoff: not run twice
        tuned = tune_momentum_observers(mo_step, p_of, rec, run, settled, theta=theta,
                                        coulomb=coulomb, v_eps=levels.v_eps)
        mo_ekf, mo_diff = tuned["mo_ekf"]["r"], tuned["mo_diff"]["r"]
    else:
        mo_ekf = run_momentum_observer(mo_step, p_of, run["q"], run["qdot"], rec.tau,
                                       K_O=K_O, dt=rec.dt, theta=theta, coulomb=coulomb,
                                       v_eps=levels.v_eps)
        mo_diff = run_momentum_observer(mo_step, p_of, rec.q,
                                        lowpass_difference(rec.q, rec.dt, cutoff), rec.tau,
                                        K_O=K_O, dt=rec.dt, theta=theta, coulomb=coulomb,
                                       v_eps=levels.v_eps)
    clock["momentum_observers_s"] = time.perf_counter() - begin
    series = {"t": rec.t, "ekf": (e_tau, e_sigma), "smoother": (s_tau, s_sigma),
              "mo_ekf": (mo_ekf, None), "mo_diff": (mo_diff, None), "online": (o_tau, o_sigma),
              "truth": rec.tau_ext}
    if link is not None:
        import casadi as ca

        series["link"] = link[0]
        series["forces"] = link_forces(ca.Function.load(link[1]), run["q"],
                                       {"ekf": (e_tau, e_cov),
                                        "smoother": (s_tau, s_cov), "mo_ekf": (mo_ekf, None),
                                        "mo_diff": (mo_diff, None), "online": (o_tau, o_cov)})
    if force is not None:
        series["contact_force"] = force
    if modes is not None:
        series["contact_probability"] = run["contact_probability"]
    series["contact"] = flags["online"]
    errors = None
    if rec.tau_ext is not None:
        found_errors = estimator_errors(_samples(series, settled), rec.tau_ext[settled],
                               {name: f[settled] for name, f in flags.items()})
        errors = {"from_t": float(rec.t[0] + SETTLE_S), **found_errors,
                  "against_mo_diff": ratios_to_mo(found_errors),
                  "by_lag": lag_errors(run, n, rec.dt, rec.tau_ext, settled, columns,
                                       {None: (s_tau, s_sigma), 0.0: (e_tau, e_sigma),
                                        lag: (o_tau, o_sigma)})}
    return ForceResult(
        model=gen.name, joints=joints, samples=int(len(rec.t)), dt=rec.dt, bag=bag,
        levels={**levels.as_dict(), "estimated": list(fit),
                "crlb_relative_std": found["log_std"],
                "fit_samples": m, "fit_windows_s": [[float(rec.t[w.start]),
                                                       float(rec.t[w.stop - 1])]
                                                      for w in windows],
                "fit_evaluations": found["evaluations"]} | (
                    {} if modes is None else {"modes": modes_summary(modes, found)}),
        momentum_observer=({"K_O": K_O, "cutoff_hz": cutoff} if tuned is None else
                           {"tuned_on_truth": True, "grid_K_O": list(TUNE_K_O),
                            "grid_cutoff_hz": list(TUNE_CUTOFF),
                            **{name: {"K_O": best["K_O"], "cutoff_hz": best["cutoff_hz"]}
                               for name, best in tuned.items()}}),
        link=None if link is None else link[0],
        model_error_floor={name: floor.tolist() for name, floor in floors.items()},
        friction={"declared": declared, "modelled": coulomb is not None,
                  "v_eps": levels.v_eps if coulomb is not None else None},
        contact={"alpha": alpha, "ekf": intervals(flags["ekf"], rec.t),
                 "smoother": intervals(flags["smoother"], rec.t),
                 "online": intervals(flags["online"], rec.t), "lag_s": lag,
                 "dead_zone": None if dead is None else dead.tolist()},
        timings_s=clock, errors=errors, series=series,
        contact_link=None if contact is None else {
            **contact.as_dict(),
            "torque_floor": {name: floor.tolist() for name, floor in torque_floors.items()}},
        band_scale={name: scale.tolist() for name, scale in scales.items()})


def fit_modes(step, gen, contact, rec, windows, **levels) -> dict:
    """:func:`runtime.force.imm.estimate_modes` over the noise fit's windows, a step per core
    (the model's, or the contact link's), the noise levels held."""
    from itogen.runtime.core.threads import threads_available

    spares = [contact.steps(0)[0] if contact is not None
              else gen.fast("force_observer_step", fresh=True)
              for _ in range(threads_available() - 1 if gen.compiled else 0)]
    return estimate_modes([step, *spares], rec.q, rec.tau, dt=rec.dt, windows=windows,
                          **levels,
                          halves=None if contact is not None else step_halves(gen))


def modes_summary(modes: dict, found: dict) -> dict:
    """The JSON's ``levels.modes``: the fitted levels, their CRLB and the likelihood they
    gain over one mode on the fit's windows."""
    return {**modes["modes"].as_dict(), "crlb_relative_std": modes["log_std"],
            "log_likelihood_gain": found["nll"] - modes["nll"],
            "fit_evaluations": modes["evaluations"]}


def _samples(series: dict, mask) -> dict:
    """The time and the estimators' series at the samples of ``mask``."""
    out = {"t": series["t"][mask]}
    for name in ESTIMATORS:
        est, sigma = series[name]
        out[name] = (est[mask], None if sigma is None else sigma[mask])
    return out


def write_outputs(result: ForceResult, out: str | Path) -> list[Path]:
    """DIR/force.json (the summary ``--json`` prints), DIR/force.csv (t, then per estimator
    and joint ``e_tau_i`` and ``e_sigma_i`` where it has a σ, the link's forces, and
    ``contact``: the online estimate's χ² test, 0 or 1), DIR/force.png, and with the truth
    DIR/force_lag.png."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    series, n = result.series, len(result.joints)
    names, blocks = ["t"], [series["t"][:, None]]
    for name in ESTIMATORS:
        est, sigma = series[name]
        for j in range(n):
            names.append(f"{name}_tau_{j + 1}")
            blocks.append(est[:, [j]])
            if sigma is not None:
                names.append(f"{name}_sigma_{j + 1}")
                blocks.append(sigma[:, [j]])
    for name, (force, sigma) in series.get("forces", {}).items():
        for axis, column in zip("xyz", force.T):
            names.append(f"{name}_force_{axis}")
            blocks.append(column[:, None])
        for axis, column in zip("xyz", [] if sigma is None else sigma.T):
            names.append(f"{name}_force_sigma_{axis}")
            blocks.append(column[:, None])
    if "contact_force" in series:           # the force at the contact link's point, online
        force, sigma = series["contact_force"]
        names += [f"contact_force_{axis}" for axis in "xyz"]
        names += [f"contact_force_sigma_{axis}" for axis in "xyz"]
        blocks += [force, sigma]
    if "contact_probability" in series:       # the IMM's contact mode, per sample
        names.append("contact_probability")
        blocks.append(series["contact_probability"][:, None])
    names.append("contact")
    blocks.append(series["contact"][:, None].astype(float))
    summary = folder / "force.json"          # what --json prints: the levels a C loop runs at
    summary.write_text(json.dumps(result.as_dict(), indent=2, allow_nan=False) + "\n")
    csv = folder / "force.csv"
    np.savetxt(csv, np.hstack(blocks), delimiter=",", header=",".join(names), comments="",
               fmt="%.10g")
    written = [csv, summary, plot_force(result, folder / "force.png")]
    if result.errors is not None:
        written.append(plot_lag(result, folder / "force_lag.png"))
    return written
