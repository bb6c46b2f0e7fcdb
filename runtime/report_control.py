"""The Chapter 4 section of ``report.md``: Table 4.4 in simulation, figures, the thesis law."""

from __future__ import annotations

import copy

import numpy as np

from runtime.plots import plot_run
from runtime.scenario import load_scenario
from runtime.simulate import simulate

#: Thesis Table 4.4 (hardware), RMS position error ×1e-3 rad: joint 1, joint 3.
THESIS_TABLE_4_4 = {"test-a": (6.09, 13.09), "test-b": (8.34, 15.76)}
EARLIER_WORKS = {"[117]": (11.9, 76.9), "[100]": (9.98, 33.1)}
#: (law, observer) rows of the table; None = the scenario's observer.
ROWS = (("fixed", None), ("lyapunov", None), ("lyapunov", "kalman-bucy"), ("workbook", None),
        ("thesis", None))
E_SWEEP = (1e2, 1e3, 1e4, 1e5, 1e6)


def _cell(summary, j):
    mean, std = summary["rms_position"]["mean"][j], summary["rms_position"]["std"][j]
    if summary["diverged"] == summary["seeds"]:
        return f"diverged ({mean:.3g} rad)" if mean is not None else "diverged"
    return f"{1e3 * mean:.2f} ± {1e3 * std:.2f}"


def section_control(report, ctx: dict) -> None:
    """Run every law under Test A and Test B and write the Table 4.4 equivalent."""
    seeds = 3 if ctx["quick"] else 20
    out = ctx["out"]
    results = {}
    rows = ["| law (observer) | test | joint 1 sim. | joint 3 sim. | thesis hardware j1 / j3 "
            "| diverged | saturated samples |", "|---|---|---|---|---|---|---|"]
    figures = []
    for scenario_name in ("test-a", "test-b"):
        scenario = load_scenario(scenario_name)
        for law, observer in ROWS:
            s = simulate(scenario, law, seeds=seeds, observer=observer, progress=False,
                         keep_runs=law in ("fixed", "lyapunov", "thesis") and observer is None)
            runs = s.pop("_runs", None)
            label = f"{law} ({observer or scenario.data['observer']})"
            results[(scenario_name, label)] = s
            hw = THESIS_TABLE_4_4[scenario_name]
            rows.append(f"| {label} | {scenario_name} | {_cell(s, 0)} | {_cell(s, 1)} | "
                        f"{hw[0]} / {hw[1]} | {s['diverged']}/{seeds} | "
                        f"{s['saturated_samples']} |")
            if runs:
                figures += plot_run(runs[0], out / "figures", f"{scenario_name}_{law}")
    ctx["control_results"] = results
    sweep = _thesis_energy_sweep(seeds=2 if ctx["quick"] else 5)
    best = _best_law(results)
    figure_lines = "\n".join(f"![{p.stem}](figures/{p.name})" for p in figures)
    report.add("Chapter 4: observer-based stochastic control (Table 4.4 in simulation)", f"""
Simulation of the Phantom Omni model (not hardware): {seeds} seeds per row, 10 s at 1 kHz,
σ_w = 1e-3 N·m·s^½, Euler–Maruyama with 10 substeps, CD-EKF unless stated, torque bound
0.45 N·m. Cells are mean ± std over seeds of the RMS of q − q_d, **×1e-3 rad**; the thesis's
column is its *hardware* result (Table 4.4). Earlier works quoted by the thesis (hardware,
noise not considered): [117] 11.9 / 76.9, [100] 9.98 / 33.1.

{chr(10).join(rows)}

Best law in simulation: **{best}**.

**The thesis's law (3.30) applied literally is not stable.** {sweep}
Its gain K̃ has rank one and points along Π psi_jac f, the open-loop Jacobian applied to the
tracking error, which is not a descent direction of that error; the torque saturates and the
joints run away. The `lyapunov` variant (SPEC §4.2) replaces psi_jac by the Lyapunov matrix S
of the nominal error dynamics and is stable at the same gain energy; the `fixed` computed-torque
gains with the same energy track best, because the rank-one Lyapunov gain acts mostly along the
(noisier) velocity error and lets the position error wander. The Kalman–Bucy observer (4.14)
is integrated with 10 RK4 substeps per sample: its Riccati term contracts P at the rate
2P/(R·dt) = 2·1e-6/(1e-7·1e-3) = 2e4 /s at the start of Test A, and RK4 is only stable for
rate·h < 2.78 (with 5 substeps the observer diverges).

{figure_lines}
""")


def _best_law(results) -> str:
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
    return (f"{label}, {verdict} the thesis's hardware RMS on both joints in both tests "
            f"(worst ratio {scores[label]:.2f})")


def _thesis_energy_sweep(seeds: int) -> str:
    """Run the literal thesis law over E = 1e2…1e6 under Test A; say how many runs diverged."""
    base = load_scenario("test-a")
    parts = []
    for E in E_SWEEP:
        scenario = copy.deepcopy(base)
        scenario.data["gain"]["E"] = E
        s = simulate(scenario, "thesis", seeds=seeds, progress=False)
        parts.append(f"E = {E:.0e}: {s['diverged']}/{seeds} diverged")
    return "Under Test A, " + "; ".join(parts) + "."
