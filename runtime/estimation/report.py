"""The Chapter 6 section of ``report.md``: the §6.5 experiment, Figs. 6.6–6.8, CRLB vs N; what
it finds is kept as the capability's :class:`EstimationResults`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from itogen.runtime.core.loader import load
from itogen.runtime.core.records import simulate_record
from itogen.runtime.core.scenario import load_scenario
from itogen.runtime.estimation.accuracy import (
    error_model,
    loglog_slope,
    monte_carlo,
    noise_to_signal,
    off_diagonal,
    spectral_radius,
    stationary_covariance,
    transient_covariance,
)
from itogen.runtime.estimation.estimate import estimate, force_accuracy, force_estimate
from itogen.runtime.estimation.plots import plot_crlb_scaling, plot_master_slave

if TYPE_CHECKING:
    from itogen.runtime.core.memo import Memo
    from itogen.runtime.report.context import ReportContext

#: Thesis §6.5 (6.36–6.37): true gains and the reported estimates (diagonals).
THESIS_TRUE = {"Kp": (1.69, 0.6), "Kd": (0.3, 0.01)}
THESIS_ESTIMATE = {"Kp": (1.71, 0.59), "Kd": (0.31, 0.0091)}
MC_NOT_RUN = "not run in a quick reproduce (`itogen check` runs it)"


@dataclass(frozen=True)
class EstimationResults:
    """What the Chapter 6 section found, for the inventory and the summary.

    Attributes
    ----------
    entries : list of str
        The names of κ's entries (``Kp[1,1]`` …), in κ's order.
    records : list of dict
        The 20 s and 100 s records' estimates, CRLB std and off-diagonal gains
        (:func:`_record_numbers`).
    force_20s : dict
        Ŵ against W on the 20 s record: ``rms_error`` (W of unit variance), ``correlation``
        per joint.
    linearized_shift_max_crlb_std : float
        The linearised estimator's largest distance to the exact MLE [CRLB std].
    stability : dict
        The slave's discrete model (:func:`_stability`): ``spectral_radius``, ``e_fold_time_s``,
        ``noise_to_signal`` (and ``…_measured``) by scenario, ``anti_damping_joint_3`` ….
    scaling : dict
        CRLB and Monte Carlo std against the record length, and their log–log slopes, by
        scenario (:func:`_scaling`).
    one_percent_samples : dict
        Samples for a CRLB std of 1 % of each Kp, observed and by the rules of thumb.
    thesis_noise : str
        What the thesis's noise level σ_E² = 0.01 does to the slave.
    n : int
        The robot's joints.
    """

    entries: list
    records: list
    force_20s: dict
    linearized_shift_max_crlb_std: float
    stability: dict
    scaling: dict
    one_percent_samples: dict
    thesis_noise: str
    n: int


def _entry_name(k: int, n: int = 2) -> str:
    """κ index → ``Kp[i,j]`` (κ = [vec Kp; vec Kd], column-major; index 2 is joint 3)."""
    name, k = ("Kp", k) if k < n * n else ("Kd", k - n * n)
    return f"{name}[{k % n + 1},{k // n + 1}]"


def _record_numbers(gen, rec) -> dict:
    """The MLE (6.29) of one record, its CRLB std, the diagonal-constrained MLE, and the
    off-diagonal gains in CRLB std from zero (what the thesis's exact zeros would need)."""
    est = estimate(gen, rec, method="ls")
    diagonal = estimate(gen, rec, method="nlp", structure="diagonal")
    truth = np.concatenate([rec.truth["Kp"].ravel(order="F"), rec.truth["Kd"].ravel(order="F")])
    std = np.sqrt(np.diag(est.crlb))
    off = off_diagonal(est.kappa, est.crlb, gen.n)
    on = np.ones(truth.size, dtype=bool)
    on[off["index"]] = False
    return {"samples": int(rec.samples), "duration_s": float(rec.samples * rec.dt),
            "kappa": est.kappa.tolist(), "crlb_std": std.tolist(), "truth": truth.tolist(),
            "over_crlb_std": ((est.kappa - truth) / std).tolist(),
            "kappa_diagonal_mle": diagonal.kappa.tolist(), "sigma_e": est.sigma_e,
            "diagonal_shift_max_crlb_std": float(np.max(np.abs(diagonal.kappa - est.kappa)[on]
                                                        / std[on])),
            "off_diagonal": {_entry_name(int(i)): {"value": float(v), "crlb_std": float(s),
                                                  "over_crlb_std": float(z)}
                             for i, v, s, z in zip(off["index"], off["value"], off["crlb_std"],
                                                   off["over_crlb_std"])}}


def _gain_table(records) -> list[str]:
    rows = ["| record | gain | true (6.36) | ours ± 2 CRLB std | (ours − true) / CRLB std | "
            "diagonal-constrained MLE | thesis (6.37) |", "|---|---|---|---|---|---|---|"]
    thesis = np.concatenate([np.diag(THESIS_ESTIMATE[k]).ravel(order="F") for k in ("Kp", "Kd")])
    for r in records:
        for k in range(len(r["kappa"])):
            off = thesis[k] == 0
            rows.append(
                f"| {r['duration_s']:.0f} s | {_entry_name(k)} | {r['truth'][k]:.4g} | "
                f"{r['kappa'][k]:.4g} ± {2 * r['crlb_std'][k]:.2g} | "
                f"{r['over_crlb_std'][k]:+.2f} | "
                f"{'0 (fixed)' if off else format(r['kappa_diagonal_mle'][k], '.4g')} | "
                f"{'0 (exact)' if off else format(thesis[k], '.4g')} |")
    return rows


def section_estimation(report, ctx: ReportContext) -> None:
    out = ctx.out / "figures"
    gen = load("phantom_omni")
    sc = load_scenario("ch6", kind="ch6")
    records, figures = [], []
    for samples in (20_000, 100_002):
        rec = simulate_record(gen, sc, samples=samples, seed=0)
        records.append(_record_numbers(gen, rec))
        if samples == 20_000:
            est = estimate(gen, rec, method="ls")
            W_hat = force_estimate(gen, rec, est)["W_hat"]
            force = force_accuracy(W_hat, rec.truth["W"][:, 2:])
            figures += plot_master_slave(rec, out, "ch6", W_hat)
            lin = estimate(gen, rec, method="linearized")
            lin_shift = float(np.max(np.abs(lin.kappa - est.kappa) / np.sqrt(np.diag(est.crlb))))
    long_record = simulate_record(gen, load_scenario("ch6-long", kind="ch6"), samples=200_002,
                                  seed=11)
    stable = _stability(gen, long_record)
    slopes, panels = _scaling(gen, ctx.quick, stable, ctx.progress, ctx.memo)
    figures.append(plot_crlb_scaling(panels, out, "ch6_crlb_vs_N",
                                     [_entry_name(k) for k in range(2 * gen.n**2)],
                                     _scaling_title(slopes)))
    needed, one_percent = _record_for_one_percent(gen, long_record)
    noisy = _thesis_noise(gen)
    mc_check = next((c for c in ctx.checks if c.name == "mle_monte_carlo_efficiency"), None)
    ctx.put("estimation", EstimationResults(
        entries=[_entry_name(k) for k in range(2 * gen.n**2)], records=records,
        force_20s=force, linearized_shift_max_crlb_std=lin_shift, stability=stable,
        scaling=slopes, one_percent_samples=one_percent, thesis_noise=noisy, n=gen.n))
    report.add("Chapter 6: master–slave estimation of the PD gains and the environment force",
               _text(records, force, lin_shift, stable, slopes, needed, noisy, mc_check, figures))


def _text(records, force, lin_shift, stable, slopes, needed, noisy, mc_check, figures) -> str:
    off = records[-1]["off_diagonal"]
    worst = max(off, key=lambda k: abs(off[k]["over_crlb_std"]))
    rho, efold = stable["spectral_radius"], stable["e_fold_time_s"]
    anti = stable["anti_damping_joint_3"]
    grow = stable["mean_square_dq_linearised"]["ch6"]
    nsr = stable["noise_to_signal"]["ch6-long"]
    measured = stable["noise_to_signal_measured"]["ch6-long"]
    s6, sl = slopes["ch6"], slopes["ch6-long"]
    figure_lines = "\n".join(f"![{p.stem}](figures/{p.name})" for p in figures)
    ch6, long = (load_scenario(name, kind="ch6").data for name in ("ch6", "ch6-long"))
    kd33, kd33_long = ch6["gains"]["Kd"][-1][-1], long["gains"]["Kd"][-1][-1]
    return f"""
Simulation (not hardware) of identical master and slave Phantom Omni models, the slave's exact
discrete model (6.9), thesis gains Kp = diag({_diagonal(ch6['gains']['Kp'])}), Kd =
diag({_diagonal(ch6['gains']['Kd'])}) (acceleration units: Kp [s⁻²], Kd [s⁻¹]), σ_E =
{ch6['sigma_e']:g} N·m·s^½ (scenario `ch6`; the thesis's "covariance 0.01"
read as σ_E² gives {noisy}). Our estimates are the exact conditional MLE (6.29) with the jointly
estimated σ_E, all 2n² = 8 entries free; the thesis does not state its record length. Index 2 of
a gain matrix is joint 3.

{chr(10).join(_gain_table(records))}

**Off-diagonal gains.** The thesis prints exact zeros off the diagonal of K̂p and K̂d (6.37); an
unconstrained MLE does not give them. Ours (± 1 CRLB std), 100 s record:
{', '.join(f"{k} = {v['value']:.3g} ± {v['crlb_std']:.2g}" for k, v in off.items())}; the
farthest from zero, {worst}, is {abs(off[worst]['over_crlb_std']):.2f} CRLB std from it (20 s
record: {_farthest(records[0]['off_diagonal'])}). Exact zeros come only from the estimate
constrained to diagonal gains (`--structure diagonal`, column "diagonal-constrained MLE"),
presumably what the thesis printed; it moves the diagonal entries by at most
{max(r['diagonal_shift_max_crlb_std'] for r in records):.2f} CRLB std here.

Environment force, 20 s record: RMS(Ŵ − W) = {force['rms_error']:.3g} (W has unit variance),
correlation of Ŵ with W = {', '.join(f'{c:.6f}' for c in force['correlation'])} (joints 1, 3).
The thesis's linearised estimator (6.13–6.24) on the same record differs from the exact MLE by
up to {lin_shift:.2f} CRLB standard deviations (its O(δq) bias).

**Finding: with the thesis's Kd[3,3] = {kd33:g} the slave's own discrete model (6.9) is unstable**
(check `ch6_thesis_gains_discrete_slave_unstable`): the spectral radius of its linearisation
A (6.44) at the master's rest point is {rho['ch6']:.7f} (`ch6-long`, Kd[3,3] = {kd33_long:g}:
{rho['ch6-long']:.7f}). The explicit step adds a negative damping ω²Δ =
{anti['omega2_dt']:.3f} s⁻¹ on joint 3 (ω² = {anti['omega2']:.1f} s⁻², Kp plus gravity's
stiffness; the spectral radius implies {anti['from_radius']:.3f}), larger than
Kd = {anti['Kd']:g}, so δq grows e-fold every {efold:.0f} s: E‖δq_s[n]‖² of (6.54) from
δq[0] = 0 is {grow[0]:.3g} / {grow[1]:.3g} / {grow[2]:.3g} rad² after 20 / 100 / 1000 s, and the
stationary covariance behind the asymptotic CRLB (6.55) does not exist. `ch6` records here are at
most 100 s; `ch6-long` is stable and used for long records.

**Noise-to-signal ratio (§6.7.2)**, E‖δq_s(∞)‖² / ‖q_m(∞)‖²: for `ch6` it does not exist — the
numerator has no limit (above). The thesis's denominator is the master's limiting position; our
master oscillates about q_m* = 0 (where (6.44) is linearised), so ‖q_m(∞)‖² = 0 and we take the
master's mean square ‖q_m‖² = {stable['master_mean_square']:.3g} rad² as the signal. For
`ch6-long`: E‖δq_s(∞)‖² = {stable['mean_square_dq_stationary']['ch6-long']:.3g} rad² (discrete
Lyapunov solution of (6.46)), NSR = {nsr:.3g}; measured on a 200 s `ch6-long` record,
mean ‖δq_s‖² / mean ‖q_m‖² = {measured:.3g}.

**Spread against record length (§6.7.2's O(1/√N)).** Log–log slopes of the standard deviation
against N (figure, legends): `ch6`, N = 10⁴–10⁵: CRLB {_range(s6['crlb'])}, Monte Carlo
{_range(s6['monte_carlo'])} ({_records(slopes['ch6']['trials'])} per N) — {_decades(s6)} decades
per decade, not ½. The information
J = Σ Xᵀ R⁻¹ X (6.50) is a sum of δq[n] δq[n]ᵀ; §6.7.2's remark gets 1/√N by taking
E δq δqᵀ bounded, but from δq[0] = 0 it grows over the record (for an undamped oscillator
∝ n, so J ∝ N² and std ∝ 1/N; with ρ > 1 faster still). The stable `ch6-long` over the same
N = 10⁴–10⁵ has slopes CRLB {_range(sl['crlb_short'])}, Monte Carlo
{_range(sl['monte_carlo_short'])}: its slowest mode decays e-fold in Δ/(1 − ρ) ≈
{sl['correlation_time_s']:.0f} s, not short against these records, so E δq δqᵀ is still
rising; over N = 10⁵–10⁶ (100–1000 s) its slopes are CRLB {_range(sl['crlb'])}, Monte Carlo
{_range(sl['monte_carlo'])}, against the −½ of a stationary δq.

Monte Carlo efficiency: {mc_check.detail if mc_check else MC_NOT_RUN}.

Record length for 1 % accuracy (one CRLB standard deviation = 1 % of the gain), from the
observed CRLB of a 200 s `ch6-long` record scaled as 1/N: {needed}. The rule of thumb
var(Kp) ≈ 2 Kp Kd / T is the bound of a unit-mass oscillator of stiffness Kp; on joint 3 gravity
adds the stiffness k_g = −Ψ₁₁ ≈ α7/α6, so the bound is 2 (Kp + k_g) Kd / T — the "generalised
rule" above — and a 1 % Kp on joint 3 needs far longer records than the rule says.

{figure_lines}
"""


def _scaling_title(slopes) -> str:
    s6, sl = slopes["ch6"], slopes["ch6-long"]
    return (f"Spread of K̂ against N: thesis gains fall {_decades(s6)} decades per decade, "
            f"ch6-long {_decades(sl)} for N ≥ 1e5 (1/√N: 0.5)\n"
            "CRLB (lines), Monte Carlo std (dots), −½ reference (dotted)")


def _diagonal(matrix) -> str:
    return ", ".join(f"{matrix[i][i]:g}" for i in range(len(matrix)))


def _decades(s) -> str:
    """The range of −slope over the entries, CRLB and Monte Carlo together."""
    values = -np.concatenate([s["crlb"], s["monte_carlo"]])
    return f"{values.min():.1f}–{values.max():.1f}"


def _farthest(off: dict) -> str:
    name = max(off, key=lambda k: abs(off[k]["over_crlb_std"]))
    return f"{name} = {off[name]['value']:.3g}, {abs(off[name]['over_crlb_std']):.2f} CRLB std"


def _range(values) -> str:
    return f"{min(values):+.2f} … {max(values):+.2f}"


def _stability(gen, rec) -> dict:
    """Spectral radius of A (6.44), E‖δq_s‖² of (6.54) and the noise-to-signal ratio of
    §6.7.2, for the thesis gains (``ch6``) and the stable ``ch6-long`` (``rec``: a record of
    it, for the measured ratio)."""
    radius, stationary, nsr, growth = {}, {}, {}, {}
    for name in ("ch6", "ch6-long"):
        sc = load_scenario(name, kind="ch6")
        A, G = error_model(gen, sc)
        n, dt = gen.n, sc.data["dt"]
        radius[name] = spectral_radius(A)
        C_q = stationary_covariance(A, G)
        stationary[name] = None if C_q is None else float(np.trace(C_q[:n, :n]))
        growth[name] = [float(np.trace(transient_covariance(A, G, round(T / dt))[:n, :n]))
                        for T in (20, 100, 1000)]
        master = sc.data["master"]
        signal = float(np.sum(np.asarray(master["amplitude"]) ** 2) / 2
                       + np.sum(np.asarray(master["offset"]) ** 2))
        # §6.7.2 with the master's mean square as the signal (its limit position q_m* is 0).
        nsr[name] = noise_to_signal(C_q, signal)
        if name == "ch6":
            anti = _anti_damping(A, sc, n, dt, radius[name])
    measured = float(np.mean(np.sum((rec.qs - rec.qm) ** 2, axis=0))
                     / np.mean(np.sum(rec.qm**2, axis=0)))
    return {"spectral_radius": radius,
            "e_fold_time_s": float(sc.data["dt"] / np.log(radius["ch6"])),
            "mean_square_dq_stationary": stationary, "mean_square_dq_linearised": growth,
            "mean_square_dq_linearised_at_s": [20.0, 100.0, 1000.0],
            "master_mean_square": signal, "noise_to_signal": nsr,
            "noise_to_signal_measured": {"ch6": None, "ch6-long": measured},
            "anti_damping_joint_3": anti}


def _anti_damping(A, sc, n, dt, radius) -> dict:
    """Joint 3's numerical negative damping in the discrete slave (6.9) with the thesis's
    gains: an explicit step of δq̈ = −ω² δq − Kd δq̇ has |λ|² ≈ 1 + (ω²Δ − Kd) Δ, so it acts
    as a damping −ω²Δ; ω² = Kp + gravity stiffness, read from A (6.44). ``from_radius``: the
    same from the measured spectral radius, Kd + 2 ln ρ / Δ."""
    j = n - 1
    omega2, kd = float(-A[n + j, j] / dt), float(sc.data["gains"]["Kd"][j][j])
    return {"omega2": omega2, "omega2_dt": omega2 * dt, "Kd": kd,
            "from_radius": kd + float(2 * np.log(radius) / dt)}


#: Samples simulated per Monte Carlo point at most (beyond 100 records of 10⁵ samples, fewer
#: records: 33 of 3·10⁵, 16 of 10⁶ — the relative sampling error of a std from M records is
#: 1/√(2(M − 1)), 18 % at 16; the CRLB lines do not depend on M).
MC_POINT_SAMPLES = 10_000_000
MC_MIN_RECORDS = 16


def _trials(name: str, samples: int, quick: bool) -> int:
    """Records at one point. The thesis-gain point at the check's length takes the check's
    400 records (``mle_monte_carlo_efficiency``: the same campaign, computed once per run)."""
    from itogen.runtime.estimation.checks import MC_SAMPLES, MC_TRIALS

    if quick:
        return 30
    if name == "ch6" and samples == MC_SAMPLES:
        return MC_TRIALS
    return max(MC_MIN_RECORDS, min(100, MC_POINT_SAMPLES // samples))


def _records(trials: list[int]) -> str:
    lo, hi = min(trials), max(trials)
    return f"{lo} records" if lo == hi else f"{lo}–{hi} records"


def _scaling(gen, quick: bool, stable: dict, progress: bool, memo: Memo):
    """CRLB std and Monte Carlo std of every entry for several record lengths, their log–log
    slopes, and the figure's panels: thesis gains (N ≤ 10⁵) and ``ch6-long`` (N ≤ 10⁶). The
    Monte Carlo points are kept in ``memo``, where the one the check ran is taken from."""
    runs = {"ch6": np.array([10_002, 30_002, 100_002]),
            "ch6-long": np.array([10_002, 30_002, 100_002, 300_002, 1_000_002])}
    slopes, panels = {}, []
    for name, lengths in runs.items():
        sc = load_scenario(name, kind="ch6")
        crlb_std, mc_std = [], []
        trials = [_trials(name, int(N), quick) for N in lengths]
        for N, M in zip(lengths, trials):
            mc = monte_carlo(gen, sc, trials=M, samples=int(N), progress=progress, memo=memo)
            crlb_std.append(np.sqrt(mc["crlb_var"]))
            mc_std.append(mc["kappa"].std(axis=0, ddof=1))
        crlb_std, mc_std = np.array(crlb_std), np.array(mc_std)
        fit = lengths >= (100_002 if name == "ch6-long" else 0)
        s = {"lengths": lengths.tolist(), "trials": trials,
             "crlb_std": crlb_std.tolist(), "mc_std": mc_std.tolist(),
             "crlb": loglog_slope(lengths[fit], crlb_std[fit]).tolist(),
             "monte_carlo": loglog_slope(lengths[fit], mc_std[fit]).tolist(),
             "fit_lengths": lengths[fit].tolist()}
        if name == "ch6-long":
            short = lengths <= 100_002
            s["crlb_short"] = loglog_slope(lengths[short], crlb_std[short]).tolist()
            s["monte_carlo_short"] = loglog_slope(lengths[short], mc_std[short]).tolist()
            s["correlation_time_s"] = float(sc.data["dt"]
                                            / (1 - stable["spectral_radius"]["ch6-long"]))
        slopes[name] = s
        rho = stable["spectral_radius"][name]
        panels.append({"lengths": lengths, "crlb_std": crlb_std, "mc_std": mc_std,
                       "crlb_slope": s["crlb"], "mc_slope": s["monte_carlo"],
                       "title": f"{name} (ρ(A) = {rho:.6f}, {_records(trials)} per N): "
                                f"slopes fitted over N = {lengths[fit][0]:.0e}–"
                                f"{lengths[fit][-1]:.0e}"})
    return slopes, panels


def _record_for_one_percent(gen, rec) -> tuple[str, dict]:
    """Samples for a CRLB std of 1 % of Kp from the ``ch6-long`` record ``rec`` (CRLB ∝ 1/N),
    against the rule var(Kp) ≈ 2 Kp Kd / T and its gravity-stiffness generalisation."""
    sc = load_scenario("ch6-long", kind="ch6")
    sp, _ = estimate(gen, rec, method="ls").crlb_std()
    n, dt, g = gen.n, rec.dt, sc.data["gains"]
    A, _ = error_model(gen, sc)
    parts, numbers = [], {}
    for j, joint in enumerate(("joint 1", "joint 3")):
        Kp, Kd = g["Kp"][j][j], g["Kd"][j][j]
        N = rec.samples * (sp[j, j] / (0.01 * Kp)) ** 2
        rule = 2 * Kp * Kd / (0.01 * Kp) ** 2 / dt
        stiffness = -A[n + j, j] / dt                        # Kp − Ψ₁₁ of (6.44)
        general = 2 * stiffness * Kd / (0.01 * Kp) ** 2 / dt
        numbers[f"Kp {joint}"] = {"observed": float(N), "rule_of_thumb": float(rule),
                                  "generalised_rule": float(general)}
        parts.append(f"Kp {joint}: N ≈ {N:.2g} samples ({N * dt:.3g} s); rule of thumb "
                     f"{rule:.2g}, generalised rule {general:.2g}")
    return "; ".join(parts), numbers


def _thesis_noise(gen) -> str:
    sc = load_scenario("ch6-thesis-noise", kind="ch6")
    rec = simulate_record(gen, sc, seed=0)
    dq = rec.qs - rec.qm
    if not np.all(np.isfinite(dq)):
        return "a slave that diverges within the record"
    rms = np.sqrt(np.mean(dq**2, axis=1))
    return (f"a slave error of RMS {rms[0]:.2g} / {rms[1]:.2g} rad on joints 1 / 3 within "
            f"{rec.samples * rec.dt:.0f} s — far outside the linearisation of (6.13)")
