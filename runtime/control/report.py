"""The Chapter 4 section of ``report.md``: Table 4.4 in simulation, the transient and the
chatter of each law, the velocity signals of §4.4 (i), Table 4.3, the thesis law, figures.

Every number is measured here and kept as the capability's :class:`ControlResults` for the
inventory and summary."""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.stats import norm

from itogen.runtime.control.plots import WINDOWS, plot_run, plot_velocity_signals, run_figure_paths
from itogen.runtime.control.simulate import DIVERGED_Q, TRANSIENT_S, run_seed, simulate
from itogen.runtime.control.velocity import SIGNALS, velocity_errors, velocity_signals
from itogen.runtime.core.loader import load
from itogen.runtime.core.plots import Background
from itogen.runtime.core.scenario import load_scenario

if TYPE_CHECKING:
    from itogen.runtime.report.context import ReportContext

#: Thesis Table 4.4 (hardware), RMS position error ×1e-3 rad: joint 1, joint 3.
THESIS_TABLE_4_4 = {"test-a": (6.09, 13.09), "test-b": (8.34, 15.76)}
EARLIER_WORKS = {"[117]": (11.9, 76.9), "[100]": (9.98, 33.1)}
#: Thesis Table 4.3 (the workbook's values): row, the pose as printed, M [kg·m²], N [N·m·s/rad].
THESIS_TABLE_4_3 = (("joint 1", "q2 = −π/4, q3 = π", 0.0031, 0.0089),
                    ("joint 2", "q2 = 0, q3 = π", 0.0022, 0.0170),
                    ("joint 3", "q2 = 0, q3 = −π/4", 0.0009, 0.0058))
#: (law, observer) rows of the table; None = the scenario's observer.
ROWS = (("fixed", None), ("lyapunov", None), ("lyapunov", "kalman-bucy"), ("workbook", None),
        ("thesis", None))
FIGURE_LAWS = ("fixed", "lyapunov", "thesis")
E_SWEEP = (1e2, 1e3, 1e4, 1e5, 1e6)
#: First seed of each test: Test A and Test B get independent noise realisations.
BASE_SEED = {"test-a": 0, "test-b": 1000}


@dataclass(frozen=True)
class ControlResults:
    """What the Chapter 4 section measured, for the inventory and the summary.

    Attributes
    ----------
    results : dict
        ``simulate``'s summary by ``(test, "law (observer)")`` (RMS errors in rad).
    best : dict
        The best law in simulation (``text``).
    sweep : list of (float, int, int)
        The printed law (3.30) under Test A: (gain energy E, diverged seeds, seeds).
    seeds : int
        Seeds per row.
    run_stats : dict
        By ``(test, law)``, numbers of the first seed's run (:func:`_run_stats`).
    r_var : dict of str to float
        Each test's encoder noise variance [rad²].
    velocity : dict
        Velocity errors of each velocity signal by test [rad/s] (:func:`_velocity`).
    table_4_3 : dict
        The model's M at Table 4.3's poses and its ratio to the workbook's.
    """

    results: dict
    best: dict
    sweep: list
    seeds: int
    run_stats: dict
    r_var: dict
    velocity: dict
    table_4_3: dict


def _mrad(summary, key, j):
    """A cell ×1e-3 rad: mean ± std over seeds, or "diverged"."""
    if summary["diverged"] == summary["seeds"]:
        return "diverged"
    mean, std = summary[key]["mean"][j], summary[key]["std"][j]
    return f"{1e3 * mean:.2f} ± {1e3 * std:.2f}"


def _plain(summary, key, j=None, fmt=".3g"):
    if summary["diverged"] == summary["seeds"]:
        return "diverged"
    value = summary[key]["mean"] if j is None else summary[key]["mean"][j]
    return "—" if value is None else format(value, fmt)


def section_control(report, ctx: ReportContext) -> None:
    """Run every law under Test A and Test B and write the Table 4.4 equivalent."""
    seeds = 3 if ctx.quick else 20
    out = ctx.out / "figures"
    results, run_stats = {}, {}
    # The figures render in another process while this section and the next ones compute;
    # the caller waits for ctx.background (see runtime.report.reproduce) before it writes.
    drawing = Background()
    ctx.background.append(drawing)
    figures: list[Path] = []
    velocity, velocity_table = _velocity(out, BASE_SEED, drawing, figures)   # figures first
    table = ["| law (observer) | test | joint 1 sim. | joint 3 sim. | thesis hardware j1 / j3 "
             "| diverged | saturated samples |", "|---|---|---|---|---|---|---|"]
    detail = ["| law (observer) | test | position, t < 0.5 s [mrad] j1 / j3 "
              "| position, t ≥ 0.5 s [mrad] j1 / j3 | velocity RMS [rad/s] j1 / j3 "
              "| torque chatter [N·m] j1 / j3 | gain chatter ‖Δ[Kp Kd]‖_F |",
              "|---|---|---|---|---|---|---|"]
    for scenario_name in ("test-a", "test-b"):
        scenario = load_scenario(scenario_name)
        base = BASE_SEED[scenario_name]
        for law, observer in ROWS:
            # The printed law diverges the same way in both tests: its figures for Test A only.
            keep = law in FIGURE_LAWS and observer is None and not (
                law == "thesis" and scenario_name == "test-b")
            s = simulate(scenario, law, seeds=seeds, base_seed=base, observer=observer,
                         progress=ctx.progress, keep_runs=keep)
            runs = s.pop("_runs", None)
            label = f"{law} ({observer or scenario.data['observer']})"
            results[(scenario_name, label)] = s
            hw = THESIS_TABLE_4_4[scenario_name]
            table.append(f"| {label} | {scenario_name} | {_mrad(s, 'rms_position', 0)} | "
                         f"{_mrad(s, 'rms_position', 1)} | {hw[0]} / {hw[1]} | "
                         f"{s['diverged']}/{seeds} | {s['saturated_samples']} |")
            detail.append(
                f"| {label} | {scenario_name} | {_mrad(s, 'rms_position_transient', 0)} / "
                f"{_mrad(s, 'rms_position_transient', 1)} | "
                f"{_mrad(s, 'rms_position_steady', 0)} / {_mrad(s, 'rms_position_steady', 1)} | "
                f"{_plain(s, 'rms_velocity', 0)} / {_plain(s, 'rms_velocity', 1)} | "
                f"{_plain(s, 'chatter_torque', 0)} / {_plain(s, 'chatter_torque', 1)} | "
                f"{_plain(s, 'chatter_gain')} |")
            if runs:
                run_stats[(scenario_name, law)] = _run_stats(runs[0])
                note = f" (simulation, seed {base})"
                stem = f"{scenario_name}_{law}"
                drawing.submit(plot_run, runs[0], out, stem, note, law=law)
                figures += run_figure_paths(runs[0], out, stem)
    sweep = _thesis_energy_sweep(seeds=2 if ctx.quick else 5, progress=ctx.progress)
    best = _best_law(results)
    table_4_3, table_4_3_text = _table_4_3()
    ctx.put("control", ControlResults(
        results=results, best=best, sweep=sweep, seeds=seeds, run_stats=run_stats,
        r_var={name: load_scenario(name).data["r_var"] for name in BASE_SEED},
        velocity=velocity, table_4_3=table_4_3))
    figure_lines = "\n".join(f"![{p.stem}](figures/{p.name})" for p in figures)
    sweep_text = "; ".join(f"E = {E:.0e}: {d}/{n} diverged" for E, d, n in sweep)
    test_a = load_scenario("test-a")
    a, kb = test_a.data, _kalman_bucy_rate(test_a.data)
    n_sub = load("phantom_omni").manifest["layouts"]["n_sub"]
    lo, hi = WINDOWS[1][1:]
    x_d0, _ = test_a.reference(np.zeros(1))           # the same reference in Test B
    qdot0 = " / ".join(f"{v:.2g}" for v in x_d0[x_d0.shape[0] // 2:, 0])
    report.add("Chapter 4: observer-based stochastic control (Table 4.4 in simulation)", f"""
Simulation of the Phantom Omni model (not hardware): {seeds} seeds per row, {a['duration']:g} s at
{1 / a['dt']:g} Hz, σ_w = {a['sigma_w']:g} N·m·s^½, Euler–Maruyama with {n_sub} substeps, CD-EKF
unless stated, torque bound {a['tau_max']} N·m. Test A uses seeds {BASE_SEED['test-a']}…,
Test B seeds {BASE_SEED['test-b']}…: the two tests see independent noise realisations. Cells
are mean ± std over seeds of the RMS of q − q_d, **×1e-3 rad**; the thesis's column is its
*hardware* result (Table 4.4).
"diverged": every seed's run diverged, by a non-finite plant state, estimate, torque,
covariance or observer state, or |q| > {DIVERGED_Q:g} rad. Earlier works quoted by the thesis
(hardware, noise not considered): [117] 11.9 / 76.9, [100] 9.98 / 33.1.

{chr(10).join(table)}

Best law in simulation: **{best['text']}**.

**The transient apart from the steady part, the velocity error and the chatter.** The thesis's
zoomed panels (a) show the first {TRANSIENT_S:g} s; here is the RMS over t < {TRANSIENT_S:g} s and
over the rest. The chatter is the RMS over the run of the sample-to-sample change of the
torque, per joint, and of the gain matrix [Kp Kd] (Frobenius norm, s⁻² and s⁻¹ entries; the
workbook's gains are constant). A law whose torque jumps by a large fraction of τ_max every
millisecond cannot go on hardware, whatever its RMS.

{chr(10).join(detail)}

**Velocity from encoder positions (§4.4 (i), Figs. 4.10–4.13).** The thesis says the EKF's
velocity estimate has no large ripples where differentiating a position would give "sharp
spikes". From the measurements z that the `fixed` loop saw (seed {BASE_SEED['test-a']} / \
{BASE_SEED['test-b']}), error against the true velocity of:
{chr(10).join(f'- *{short}*: {long}' for short, long in SIGNALS.values())}

{velocity_table}

The spike factor is peak/RMS of the steady part: about 4 for every signal; the median of
that ratio for {velocity['steady_samples']:,} independent Gaussian samples is \
{velocity['gaussian_peak']:.2f} — differentiating does not make *spikes*, it makes the whole signal
noisier, by the factors in the RMS columns. The low-pass differentiator's transient peak is
its start from rest while the joints already move (q̇_d(0) = {qdot0} rad/s, joints 1 / 3).

**Table 4.3 (the workbook's M and N at three poses) against the model.** {table_4_3_text}

**The thesis's law (3.30) applied literally is not stable.** Under Test A, {sweep_text}.
Its gain K̃ has rank one and points along Π psi_jac f, the open-loop Jacobian applied to the
tracking error, which is not a descent direction of that error; the torque saturates and the
joints run away. The `lyapunov` variant (itogen's own) replaces psi_jac by the Lyapunov matrix S
of the nominal error dynamics and is stable at the same gain energy, but its gains switch by
hundreds of s⁻² from one sample to the next (the gain chatter above; see its gains figure):
K̃ is proportional to f fᵀ/‖f‖, so the direction of the noisy observed error f sets the gain.
The `fixed` computed-torque gains with the same energy track best, because the rank-one
Lyapunov gain acts mostly along the (noisier) velocity error and lets the position error
wander. The Kalman–Bucy observer (4.14) is integrated with {kb['substeps']} substeps per sample,
each the EKF's L-stable prediction then the measurement term alone, which over a substep is
exactly a Kalman update with covariance R·{kb['substeps']}: P stays positive semidefinite for
any P. RK4 substeps of (4.14) would not: the Riccati term contracts P at the rate
2P/(R·dt) = 2·{kb['p']:g}/({kb['R']:g}·{kb['dt']:g}) = {kb['rate']:.3g} /s at the start of
Test A, rate·h = {kb['rate_h']:.3g} per substep, just inside RK4's stability limit 2.785, and
P(0) ten times larger (rate·h = {10 * kb['rate_h']:.3g}) made them return NaN.

Figures: each run's tracking and errors over the whole run beside the thesis's zoomed
windows (a) {TRANSIENT_S:g} s of transient and (b) {hi - lo:g} s from t = {lo:g} s; in the tracking
figures the estimate is the wide light line under the actual one. Runs that diverge are drawn until
|q| > {DIVERGED_Q:g} rad, in rad.

{figure_lines}
""")


def _run_stats(run) -> dict:
    """Numbers of one kept run the inventory needs: the largest |q̇|, the peak |q − q_d| in
    the transient and after it, and how far the gains are from constant late in the run
    (std / |mean| of each Kp entry over t ≥ 5 s; 0 for constant gains)."""
    n = run.x.shape[0] // 2
    late, transient = run.t >= 5.0, run.t < TRANSIENT_S
    e = np.abs(run.x[:n] - run.x_d[:n])
    with np.errstate(all="ignore"):
        stats = {"max_abs_velocity": float(np.nanmax(np.abs(run.x[n:]))),
                 "peak_error_transient": np.nanmax(e[:, transient], axis=1).tolist(),
                 "peak_error_steady": np.nanmax(e[:, ~transient], axis=1).tolist()}
        if not late.any():       # a run shorter than 5 s (a quick reproduce): no late window
            return stats
        Kp = run.Kp[:, late]
        mean = np.abs(Kp.mean(axis=1))
        cv = np.where(Kp.std(axis=1) == 0, 0.0, Kp.std(axis=1) / np.where(mean > 0, mean,
                                                                            np.inf))
        return stats | {"gain_cv_late": cv.tolist(),
                        "gain_norm_late": float(np.median(np.linalg.norm(
                            np.vstack([run.Kp[:, late], run.Kd[:, late]]), axis=0)))}


def _velocity(out, base_seed, drawing, figures):
    """Velocity errors of every signal for the `fixed` loop under Test A and Test B; their
    figures go to ``drawing`` (a :class:`runtime.core.plots.Background`), their paths to
    ``figures``."""
    gen = load("phantom_omni")
    out.mkdir(parents=True, exist_ok=True)
    rows = ["| test | signal | RMS, t < 0.5 s [rad/s] j1 / j3 | RMS, t ≥ 0.5 s j1 / j3 "
            "| peak, t < 0.5 s j1 / j3 | peak, t ≥ 0.5 s j1 / j3 | spike factor j1 / j3 |",
            "|---|---|---|---|---|---|---|"]
    result = {}
    for name in ("test-a", "test-b"):
        sc = load_scenario(name)
        wb, dt = sc.data["workbook"], sc.data["dt"]
        run = run_seed(gen, sc, "fixed", base_seed[name])
        errors = velocity_errors(run, dt, wb["omega_c"], wb["zeta_c"])
        result[name] = errors
        steady = int(np.count_nonzero(run.t >= TRANSIENT_S))
        for signal, (short, _) in SIGNALS.items():
            e = errors[signal]
            rows.append(f"| {name} | {short} | " + " | ".join(
                " / ".join(f"{v:.3g}" for v in e[key])
                for key in ("rms_transient", "rms_steady", "peak_transient", "peak_steady",
                            "spike_factor")) + " |")
        figures.append(out / f"{name}_velocity_signals.png")
        drawing.submit(plot_velocity_signals,
            run, velocity_signals(run, dt, wb["omega_c"], wb["zeta_c"]), figures[-1],
            f"{name}: velocity error of each velocity signal, fixed law "
            f"(simulation, seed {base_seed[name]})")
    # The median of max |Z_i| / σ over `steady` independent Gaussian samples.
    result |= {"steady_samples": steady,
               "gaussian_peak": float(norm.ppf((1 + 0.5 ** (1 / steady)) / 2))}
    return result, "\n".join(rows)


def _kalman_bucy_rate(a: dict) -> dict:
    """The Kalman–Bucy Riccati term's contraction rate 2P/(R·dt) at the start of the scenario
    with data ``a`` and its product with one substep h (an RK4 substep of it would be stable
    on the real axis only for rate·h < 2.785)."""
    from itogen.symbolic.stochastic.observers.kalman_bucy import KB_SUBSTEPS

    p, R, dt = a["initial"]["p_position"], a["r_var"], a["dt"]
    rate = 2 * p / (R * dt)
    return {"p": p, "R": R, "dt": dt, "rate": rate, "substeps": KB_SUBSTEPS,
            "rate_h": rate * dt / KB_SUBSTEPS}


def _table_4_3():
    """The model's M at the poses of Table 4.3 that the joint-2-locked model can take."""
    gen = load("phantom_omni")
    M = {q3: np.array(gen.M([0.0, q3], gen.theta_nominal)) for q3 in (np.pi, -np.pi / 4)}
    q3 = np.linspace(-np.pi, np.pi, 7201)
    m11 = np.array(gen.M.map(q3.size)(np.vstack([np.zeros_like(q3), q3]),
                                      gen.theta_nominal))[0, 0::2]
    model = {"joint 1": float(M[np.pi][0, 0]), "joint 3": float(M[-np.pi / 4][1, 1])}
    rows = ["| row | pose (Table 4.3) | M, workbook [kg·m²] | M, model (Table 4.2) "
            "| ratio | N, workbook [N·m·s/rad] |", "|---|---|---|---|---|---|"]
    ratios = {}
    for row, pose, m, n in THESIS_TABLE_4_3:
        if row in model:
            ratios[row] = model[row] / m
            cell = (f"{model[row]:.3g} (m11 at q3 = π, q2 = 0)" if row == "joint 1"
                    else f"{model[row]:.3g} (m33 = α6, constant)")
            ratio = f"{ratios[row]:.2f}"
        else:
            cell, ratio = "— (joint 2 is locked in the model)", "—"
        rows.append(f"| {row} | {pose} | {m} | {cell} | {ratio} | {n} |")
    text = ("The model with Table 4.2's parameters (joint 2 locked at q2 = 0) gives\n\n"
            + "\n".join(rows) + "\n\n"
            f"m11(q3) takes the workbook's joint-1 value {THESIS_TABLE_4_3[0][2]} only near "
            f"q3 = {_crossings(q3, m11, THESIS_TABLE_4_3[0][2])} rad, not at π (the workbook's "
            "pose also has q2 = −π/4, which the locked model cannot take); α6 is "
            f"{ratios['joint 3']:.2f}× the workbook's joint-3 inertia. The workbook's N is a "
            "viscous coefficient [N·m·s/rad]; the model (4.2–4.8) has no viscous friction, so "
            "that column has no counterpart. Table 4.3 and Table 4.2 are not the same robot "
            "model; the thesis uses Table 4.2.")
    return {"model": model, "ratio": ratios}, text


def _crossings(x, y, level) -> str:
    """Where y crosses ``level`` (linear interpolation), as a comma-separated list."""
    d = y - level
    k = np.nonzero((d[:-1] > 0) != (d[1:] > 0))[0]
    return ", ".join(f"{x[i] - d[i] * (x[i + 1] - x[i]) / (d[i + 1] - d[i]):.2f}" for i in k)


def _best_law(results) -> dict:
    """The law with the smallest worst-case ratio to the thesis's hardware numbers."""
    scores = {}
    for (scenario, label), s in results.items():
        if s["diverged"]:
            scores[label] = np.inf
            continue
        ratio = max(1e3 * s["rms_position"]["mean"][j] / THESIS_TABLE_4_4[scenario][j]
                    for j in range(2))
        scores[label] = max(scores.get(label, 0.0), ratio)
    label = min(scores, key=scores.get)
    verdict = "below" if scores[label] < 1 else "not below"
    return {"law": label, "worst_ratio": float(scores[label]),
            "text": f"{label}, {verdict} the thesis's hardware RMS on both joints in both tests "
                    f"(worst ratio {scores[label]:.2f})"}


def _thesis_energy_sweep(seeds: int, progress: bool = False) -> list[tuple[float, int, int]]:
    """Run the literal thesis law over E = 1e2…1e6 under Test A: (E, diverged, seeds)."""
    base = load_scenario("test-a")
    result = []
    for E in E_SWEEP:
        scenario = copy.deepcopy(base)
        scenario.data["gain"]["E"] = E
        s = simulate(scenario, "thesis", seeds=seeds, progress=progress)
        result.append((E, s["diverged"], seeds))
    return result
