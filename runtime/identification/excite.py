"""``itogen excite``: the trajectory to record for identifying a URDF's base parameters.

A periodic finite Fourier series per joint (Swevers et al. 1997, the form of
:mod:`symbolic.identification.excitation`) is chosen by IPOPT for the information it gives
about the base parameters (by default log det of it scaled to unit diagonal, or D-optimal),
within the URDF's position, speed and effort limits with margins, at rest at both ends; a
random multisine of the same amplitude is its yardstick. Both
are evaluated at 1 kHz over the record; the optimised one is written as ``excite.csv``, with
its summary ``excite.json`` and its figure ``excite.png``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from itogen.runtime.core.arguments import add_urdf, add_urdf_options, urdf_options
from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.writing import write_all

#: The record's sample rate [Hz]: the period and the record are whole milliseconds.
RATE = 1000
#: The longest default period [s]; a longer record repeats the period.
LONGEST_PERIOD = 10.0
HARMONICS, MARGIN = 8, 0.1
#: The design's samples over a period (UR5 takes ~35 s, panda ~50 s; docs/identification.md).
SAMPLES = 40
#: IPOPT's iterations at most (limited-memory Hessian): what bounds the time. Its last iterate
#: is used when it stops there or its step fails (then checked against the limits as any).
MAX_ITER, LAST_ITERATE = 300, ("Maximum_Iterations_Exceeded", "Error_In_Step_Computation")
#: Samples of the stacked regressor factorised at once.
CHUNK = 4000
KINDS = ("position", "velocity", "effort")
#: The design criteria (symbolic.identification.excitation.CRITERIA) and the default.
CRITERIA, CRITERION = ("scaled-d", "d"), "scaled-d"


def add_arguments(p) -> None:
    """``itogen excite``'s options on the parser ``p``."""
    p.description = (
        "Design the trajectory to record for identifying a robot's base parameters: joint j "
        "follows the periodic Fourier series q_j(t) = q_j0 + Σ_l (a_jl sin(ω_f l t) + b_jl "
        "cos(ω_f l t))/(ω_f l) of Swevers et al. (1997), q_j0 the middle of its range, with "
        "the coefficients IPOPT finds to maximise log det of the base parameters' information "
        "scaled to unit diagonal (--criterion) within the URDF's position, speed and effort "
        "limits less the margins, at rest at both ends. A random multisine of the same "
        "amplitude is the yardstick of its condition number. Writes DIR/excite.csv (t,q_1..q_n,"
        "qd_1..qd_n,qdd_1..qdd_n at 1 kHz, the period repeated over the record), "
        "DIR/excite.json (coefficients, condition numbers, limits used, IPOPT's status) and "
        "DIR/excite.png.")
    add_urdf(p.add_mutually_exclusive_group(required=True))
    add_urdf_options(p)
    p.add_argument("--seconds", type=float, required=True, metavar="S",
                   help="the record's length [s] (rounded up to whole periods, so that it "
                        "ends at rest)")
    p.add_argument("--period", type=float, metavar="T",
                   help="the trajectory's period [s], at most S (default: S, or the longest "
                        f"period ≤ {LONGEST_PERIOD:g} s that fits S a whole number of times)")
    p.add_argument("--harmonics", type=int, default=HARMONICS, metavar="L",
                   help=f"the harmonics of each joint's series (default: {HARMONICS})")
    p.add_argument("--margin", type=float, default=MARGIN, metavar="M",
                   help="the fraction of each limit kept free: of the position range at each "
                        f"end, of the speed and effort limits (default: {MARGIN:g})")
    p.add_argument("--samples", type=int, default=SAMPLES, metavar="K",
                   help="the design's samples over a period, where the limits are imposed "
                        f"and the information summed (default: {SAMPLES})")
    p.add_argument("--criterion", choices=CRITERIA, default=CRITERION,
                   help="what IPOPT maximises: scaled-d, log det of the information with its "
                        "columns scaled to unit diagonal (the log det of the regressor's "
                        "columns' correlation matrix: 0 for orthogonal columns, condition "
                        "number 1), or d, log det of the information itself (D-optimal, which "
                        f"also rewards large columns) (default: {CRITERION})")
    p.add_argument("--max-iter", type=int, default=MAX_ITER, metavar="N",
                   help=f"IPOPT's iterations at most (default: {MAX_ITER})")
    p.add_argument("--seed", type=int, default=0,
                   help="the seed of IPOPT's random start and of the random multisine "
                        "(default: 0)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="write DIR/excite.csv, DIR/excite.json and DIR/excite.png")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def timing(seconds: float, period: float | None) -> tuple[int, int, list[str]]:
    """(period, record) in whole milliseconds, the record a whole number of periods (so that
    it ends at rest), and notes of what was rounded."""
    if not (math.isfinite(seconds) and seconds >= 1 / RATE):
        raise ItogenError.naming(f"{{seconds}} must be a finite number of seconds ≥ 0.001, "
                                 f"not {seconds:g}")
    record, notes = round(seconds * RATE), []
    if period is None:
        period_ms = math.ceil(record / math.ceil(record / (LONGEST_PERIOD * RATE)))
    elif not (math.isfinite(period) and 0 < period <= seconds):
        raise ItogenError.naming(f"{{period}} must be a positive number of seconds at most "
                                 f"{{seconds}} ({seconds:g}), not {period:g}")
    else:
        period_ms = max(1, round(period * RATE))
        if abs(period_ms - period * RATE) > 1e-6:
            notes.append(f"the period is rounded to {period_ms / RATE:g} s (whole ms)")
    total = math.ceil(record / period_ms) * period_ms
    if abs(total - seconds * RATE) > 1e-6:
        notes.append(f"the record is {total / RATE:g} s, not {seconds:g} s: whole "
                     f"{period_ms / RATE:g} s periods at 1 kHz, so that it ends at rest")
    return period_ms, total, notes


def check_options(harmonics: int, margin: float, samples: int, seed: int,
                  max_iter: int) -> None:
    """Refuse, in one line naming it, an option out of its range."""
    if harmonics < 1:
        raise ItogenError.naming(f"{{harmonics}} must be at least 1, not {harmonics}")
    if not 0 <= margin < 0.5:
        raise ItogenError.naming(f"{{margin}} must be in [0, 0.5) (a fraction of each "
                                 f"limit), not {margin:g}")
    if samples < 2 * harmonics + 1:
        raise ItogenError.naming(f"{{samples}} must be at least 2·{{harmonics}} + 1 = "
                                 f"{2 * harmonics + 1} (to see the highest harmonic), not "
                                 f"{samples}")
    if seed < 0 or max_iter < 1:
        raise ItogenError.naming(f"{{seed}} must be ≥ 0 and {{max_iter}} ≥ 1, not {seed} and "
                                 f"{max_iter}")


def rest(series, x) -> np.ndarray:
    """x projected (orthogonally) to rest at both ends: Σ_l a_jl = 0 and Σ_l l b_jl = 0."""
    a, b = series.split(np.array(x, float))
    weights = np.arange(1, series.harmonics + 1.0)
    a = a - a.mean(axis=1, keepdims=True)
    b = b - np.outer(b @ weights, weights) / (weights @ weights)
    return np.concatenate([a.ravel(), b.ravel()])


def torque_function(model):
    """``tau(q, q̇, q̈) → τ``, the model's torque at the URDF's values W p⁰: the RNEA with the
    bodies' spatial inertias of π⁰ (Featherstone Table 5.1) plus the friction regressor's φ⁰,
    lifted and projected as the regressor is. The same τ as W p⁰ (the tests check it) in a
    third of the SX nodes: the effort limits' Jacobian is most of IPOPT's time."""
    import casadi as ca

    from itogen.symbolic.dynamics import spatial
    from itogen.symbolic.dynamics.models.kinematic_tree import GRAVITY
    from itogen.symbolic.dynamics.regressor import friction_regressor_function, spatial_inertia_of

    tree, p, n = model.tree, model.prior, model.n
    q, qd, qdd = (ca.SX.sym(s, n) for s in ("q", "qd", "qdd"))
    lift = tree.coordinates.lift
    inertias = [spatial_inertia_of(ca.DM(p[10 * b:10 * b + 10])) for b in range(len(tree.joints))]
    tau = spatial.rnea(tree.joints, inertias, lift(q), lift(qd, offset=False),
                       lift(qdd, offset=False), GRAVITY)
    tau = tree.coordinates.project(tau) + friction_regressor_function(n)(qd) @ ca.DM(
        p[model.inertial:])
    return ca.Function("tau", [q, qd, qdd], [tau], ["q", "qd", "qdd"], ["tau"])


class Design:
    """One robot's design: its series, limits with margins, q0, the base regressor and torque
    Functions, and a coefficient vector's trajectory at 1 kHz over one period (both ends)."""

    def __init__(self, model, period_ms: int, harmonics: int, margin: float):
        import dataclasses

        import casadi as ca

        from itogen.symbolic.identification.excitation import FourierSeries

        self.model, self.series = model, FourierSeries(model.n, harmonics, period_ms / RATE)
        self.limits = dataclasses.replace(model.limits, margin=margin)
        self.lower = np.asarray(self.limits.lower, float)
        self.upper = np.asarray(self.limits.upper, float)
        self.q0 = (self.lower + self.upper) / 2
        q, qd, qdd = (ca.SX.sym(s, model.n) for s in ("q", "qd", "qdd"))
        W_b = model.regressor(q, qd, qdd)[:, list(model.base.independent)]
        self.base_regressor = ca.Function("Y_b", [q, qd, qdd], [W_b])
        self.torque = torque_function(model)
        self.t = np.arange(period_ms + 1) / RATE
        self._fourier = self.series.function().map(len(self.t))
        self._tau = self.torque.map(len(self.t))

    def trajectory(self, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q̇, q̈) at :attr:`t`, each (period's samples + 1) × n."""
        return tuple(np.array(v).T for v in self._fourier(x, self.q0, self.t))

    def use(self, x) -> dict:
        """The fraction of each limit used, per kind and joint, over the period (None: no
        limit): position as max |q − q0| over half the range (1 at a limit; the margins allow
        1 − 2m), speed and effort as max |value| over the limit (the margins allow 1 − m)."""
        q, qd, qdd = self.trajectory(x)
        used = {"position": np.max(np.abs(q - self.q0), axis=0) / ((self.upper - self.lower) / 2)}
        for kind, values, limit in (("velocity", qd, self.limits.velocity), ("effort", np.array(
                self._tau(q.T, qd.T, qdd.T)).T, self.limits.effort)):
            used[kind] = [None if lim is None else np.max(np.abs(values[:, j])) / lim
                          for j, lim in enumerate(limit)]
        return {k: [None if u is None else float(u) for u in v] for k, v in used.items()}

    def worst(self, x) -> float:
        """The largest use over what the margins allow (≤ 1: within them)."""
        m, used = self.limits.margin, self.use(x)
        return max(u / (1 - 2 * m if kind == "position" else 1 - m)
                   for kind in KINDS for u in used[kind] if u is not None)

    def inside(self, x, target: float = 1.0 - 1e-9) -> np.ndarray | None:
        """x scaled down until its worst use is at most ``target`` (positions and speeds scale
        with it, efforts nearly), or None when no scale brings it inside."""
        for _ in range(60):
            worst = self.worst(x)
            if not math.isfinite(worst):
                return None
            if worst <= target:
                return x
            x = x * min(target / worst, 0.9)
        return None

    def information(self, x, periods: int) -> tuple[np.ndarray, int]:
        """R of the QR factorisation of the base regressor stacked at 1 kHz over ``periods``
        periods and the end, and the samples' count. R's columns have the stacked regressor's
        norms and RᵀR is its information, so R has the record's scaled condition number."""
        from itogen.symbolic.identification.base_parameters import stacked

        q, qd, qdd = self.trajectory(x)
        R, K = np.zeros((0, self.model.base.count)), len(self.t) - 1
        for k in range(0, K, CHUNK):
            s = slice(k, min(k + CHUNK, K))
            R = np.linalg.qr(np.vstack([R, stacked(self.base_regressor, q[s], qd[s], qdd[s])]),
                             mode="r")
        end = stacked(self.base_regressor, q[:1], qd[:1], qdd[:1])
        return np.linalg.qr(np.vstack([math.sqrt(periods) * R, end]), mode="r"), periods * K + 1


def optimise(design: Design, samples: int, rng, max_iter: int,
             criterion: str = CRITERION) -> tuple[np.ndarray, dict]:
    """IPOPT's coefficients for ``criterion``, from a random start at rest well within the
    limits, and its stats."""
    import casadi as ca

    from itogen.symbolic.identification.excitation import excitation_nlp

    start = design.inside(rest(design.series, rng.normal(size=design.series.size)), target=0.5)
    if start is None:
        raise ItogenError(f"{design.model.urdf}: no motion about the middle of the joints' "
                          "ranges keeps within the effort limits less the margins")
    problem, bounds = excitation_nlp(design.series, design.q0, design.base_regressor,
                                     design.torque, design.limits, samples, criterion)
    solver = ca.nlpsol("excite", "ipopt", problem, {
        "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
        "ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": max_iter})
    x, stats = np.array(solver(x0=start, **bounds)["x"]).ravel(), solver.stats()
    # IPOPT's rest and limits hold to its tolerances and at the samples only: rest is made
    # exact, then the 1 kHz trajectory brought within the margins (a few % at most)
    usable = stats["success"] or stats["return_status"] in LAST_ITERATE
    found = design.inside(rest(design.series, x)) if usable and np.all(np.isfinite(x)) else None
    if found is None:
        raise ItogenError(f"IPOPT found no trajectory within the limits less the margins "
                          f"({stats['return_status']} after {stats['iter_count']} iterations)")
    return found, stats


def multisine(design: Design, x, rng) -> np.ndarray:
    """A random series at rest, scaled per joint to the same peak |q − q0| as ``x``'s."""
    xr = rest(design.series, rng.normal(size=design.series.size))
    peak = [np.max(np.abs(design.trajectory(v)[0] - design.q0), axis=0) for v in (x, xr)]
    a, b = design.series.split(xr)
    scale = (peak[0] / np.where(peak[1] > 0, peak[1], 1.0))[:, None]
    return np.concatenate([(a * scale).ravel(), (b * scale).ravel()])


def excite(urdf, *, seconds: float, period: float | None = None, harmonics: int = HARMONICS,
           margin: float = MARGIN, samples: int = SAMPLES, seed: int = 0,
           max_iter: int = MAX_ITER, criterion: str = CRITERION, lock=None,
           fix_inertia: bool = False):
    """A URDF's exciting trajectory: (summary, (t, q, q̇, q̈) of the record, the design)."""
    from itogen.runtime.identification.model import identification_model
    from itogen.symbolic.identification.excitation import condition_number

    clock = time.perf_counter()
    period_ms, total_ms, notes = timing(seconds, period)
    check_options(harmonics, margin, samples, seed, max_iter)
    model = identification_model(urdf, lock=lock, fix_inertia=fix_inertia)
    r, n, joints = model.base.count, model.n, model.tree.q_joints
    if samples * n < r:
        raise ItogenError.naming(f"{{samples}} must be at least {-(-r // n)} for the {r} base "
                                 f"parameters of {n} joints, not {samples}")
    if unlimited := [j.name for j in joints if j.lower is None or j.upper is None]:
        notes.append(f"no position limits (taken as [-π, π]): {', '.join(unlimited)}")
    for kind in ("velocity", "effort"):
        if missing := [j.name for j in joints if not (getattr(j, kind) or 0) > 0]:
            notes.append(f"no {kind} limit declared: {', '.join(missing)}")
    design, rng = Design(model, period_ms, harmonics, margin), np.random.default_rng(seed)
    x, stats = optimise(design, samples, rng, max_iter, criterion)
    xr, periods = multisine(design, x, rng), total_ms // period_ms
    summary = {"urdf": str(urdf), "joints": model.joints, "seconds": total_ms / RATE,
               "period": period_ms / RATE, "periods": periods, "harmonics": harmonics,
               "samples": samples, "margin": margin, "seed": seed, "criterion": criterion,
               "q0": design.q0.tolist(), "base_parameters": r}
    # the yardsticks: the multisine as it is (faster than the limits allow, as a rule), and
    # scaled down as a whole until it keeps within them
    for key, v in {"": x, "_random": xr, "_random_within_limits": design.inside(xr)}.items():
        R, count = design.information(v, periods) if v is not None else (None, 1)
        summary["condition_number" + key] = None if R is None else condition_number(R)
        # log det of the information per 1 kHz sample, Σ Y_bᵀ Y_b / N (unscaled columns)
        log_r = None if R is None else 2 * np.sum(np.log(np.abs(np.diag(R))))
        summary["log_det_information" + key] = None if R is None else float(
            log_r - r * math.log(count))
        # scaled to unit diagonal: what --criterion scaled-d maximises (≤ 0, 0: orthogonal)
        summary["log_det_scaled_information" + key] = None if R is None else float(
            log_r - np.sum(np.log(np.sum(R ** 2, axis=0))))
        used = design.use(v) if v is not None else {k: [] for k in KINDS}
        summary["limits_use" + key] = {k: max((u for u in used[k] if u is not None),
                                              default=None) for k in KINDS}
        summary.update({} if key else {"limits_use_per_joint": used})
    summary["condition_number_ratio"] = (summary["condition_number"]
                                         / summary["condition_number_random"])
    summary["limits_allowed"] = {"position": 1 - 2 * margin, "velocity": 1 - margin,
                                 "effort": 1 - margin}
    a, b = design.series.split(x)
    summary["coefficients"] = {"a": a.tolist(), "b": b.tolist()}
    summary["ipopt"] = {"status": stats["return_status"], "iterations": stats["iter_count"],
                        "success": bool(stats["success"])}
    summary["notes"] = notes
    q, qd, qdd = design.trajectory(x)
    rows = np.concatenate([np.arange(len(design.t) - 1)] * periods + [[0]])
    summary["time_taken_s"] = time.perf_counter() - clock
    return summary, (np.arange(total_ms + 1) / RATE, q[rows], qd[rows], qdd[rows]), design


def write_csv(path: Path, t, q, qd, qdd) -> None:
    """The record: t, q_1..q_n, qd_1..qd_n, qdd_1..qdd_n, 17 significant digits."""
    names = ["t"] + [f"{s}_{j + 1}" for s in ("q", "qd", "qdd") for j in range(q.shape[1])]
    np.savetxt(path, np.column_stack([t, q, qd, qdd]), delimiter=",", header=",".join(names),
               comments="", fmt="%.17g")


def write_png(path: Path, t, q, design: Design, joints) -> None:
    """q(t) per joint, with its limits (solid) and the margins (dotted)."""
    from itogen.runtime.core.plots import plt, save

    n, m = q.shape[1], design.limits.margin
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.6 * n + 0.6), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        lo, hi = design.lower[j], design.upper[j]
        ax.plot(t, q[:, j], lw=1)
        for y, style in ((lo, "-"), (hi, "-"), (lo + m * (hi - lo), ":"),
                         (hi - m * (hi - lo), ":")):
            ax.axhline(y, color="0.4", ls=style, lw=0.8)
        ax.set_ylabel(f"{joints[j]}\n[rad or m]", fontsize=7)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle("itogen excite: q(t), its limits (solid) and margins (dotted)", fontsize=9)
    save(fig, path)


def run(args) -> int:
    """``itogen excite``: design, write DIR's three files, print the summary."""
    options = urdf_options(args)
    timing(args.seconds, args.period)                    # refused before the model is made
    check_options(args.harmonics, args.margin, args.samples, args.seed, args.max_iter)
    summary, (t, q, qd, qdd), design = excite(
        args.urdf, seconds=args.seconds, period=args.period, harmonics=args.harmonics,
        margin=args.margin, samples=args.samples, seed=args.seed, max_iter=args.max_iter,
        criterion=args.criterion, **options)
    text = json.dumps(summary, indent=2, allow_nan=False)
    paths = write_all(args.out, {
        "excite.csv": lambda p: write_csv(p, t, q, qd, qdd),
        "excite.json": lambda p: p.write_text(text + "\n"),
        "excite.png": lambda p: write_png(p, t, q, design, summary["joints"])})
    for path in paths:
        print(f"wrote {path}", file=sys.stderr)
    print(text if args.json else summary_text(summary))
    return 0


def summary_text(s: dict) -> str:
    """The terminal text of ``itogen excite``."""
    used = s["limits_use"]
    within = s["condition_number_random_within_limits"]
    lines = [f"{Path(s['urdf']).stem}: {s['seconds']:g} s at 1 kHz, {s['periods']} × "
             f"{s['period']:g} s period, {s['harmonics']} harmonics, {s['base_parameters']} "
             "base parameters",
             f"condition number {s['condition_number']:.4g}; a random multisine of the same "
             f"amplitude: {s['condition_number_random']:.4g} (ratio "
             f"{s['condition_number_ratio']:.3g}), scaled within the limits: "
             + ("none" if within is None else f"{within:.4g}"),
             f"log det information per sample {s['log_det_information']:.4g}, scaled to unit "
             f"diagonal {s['log_det_scaled_information']:.4g} (the multisine: "
             f"{s['log_det_information_random']:.4g}, "
             f"{s['log_det_scaled_information_random']:.4g})",
             f"limits used (margin {s['margin']:g}; position from the middle, 1 at a limit): "
             + ", ".join(f"{k} (no limit)" if used[k] is None else f"{k} {used[k]:.2f}"
                         for k in KINDS),
             f"IPOPT ({s['criterion']}): {s['ipopt']['status']} after "
             f"{s['ipopt']['iterations']} iterations; "
             f"{s['time_taken_s']:.1f} s"]
    return "\n".join(lines + [f"note: {note}" for note in s["notes"]])
