"""The performance section of ``report.md``, from ``itogen bench --quick`` (or, when the output
folder holds a ``bench.json`` written by a full ``itogen bench --out DIR``, from that): each
figure beside its anchor — the 1 kHz control period, a Python loop, Pinocchio — and what it
means for a user."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from itogen.runtime.report.context import ReportContext

#: The control period the figures are read against: the thesis's loop runs at 1 kHz [s].
PERIOD_S = 1e-3
#: The length of a record the MLE's figure is read against: Chapter 6's 20 s at 1 kHz.
RECORD_SAMPLES = 20_000


def _fmt(v, unit=""):
    return "not measured" if v is None else f"{v:.3g}{unit}"


def _scaling_table(sc: dict) -> str:
    from itogen.runtime.bench.scaling import SCALING_COLUMNS

    cols = SCALING_COLUMNS
    rows = ["| model | " + " | ".join(label for _, label in cols) + " |",
            "|---" * (len(cols) + 1) + "|"]
    for r in sc["rows"]:
        rows.append(f"| {r['model']} | " + " | ".join(_fmt(r[k]) if isinstance(r[k], float)
                                                       else str(r[k]) for k, _ in cols) + " |")
    rows.append("| fitted exponent in n | | " + " | ".join(
        _fmt(sc["exponents"].get(k)) for k, _ in cols[1:]) + " |")
    return "\n".join(rows)


def _share(seconds: float | None, of: float) -> str:
    return "not measured" if seconds is None else f"{100 * seconds / of:.2g} %"


def figure_rows(r: dict) -> list[str]:
    """The table's rows: figure, measured, what it means, its anchor measured in the same run."""
    step = r["control_step_ns"]
    loop, python = r["closed_loop_samples_per_s"], r["python_loop_samples_per_s"]
    mle = r["mle_samples_per_s"]
    rows = ["| figure | measured | what it means | anchor (same run) |", "|---|---|---|---|",
            f"| one control step (EKF, gain, computed torque) in C | {_fmt(step, ' ns')} | "
            f"{_share(step and step * 1e-9, PERIOD_S)} of a 1 kHz loop's 1 ms period | the "
            f"same step called from Python: {_fmt(r['python_vm_call_us'], ' µs')} (CasADi), "
            f"{_fmt(r['numpy_step_us'], ' µs')} (numpy) |",
            f"| the closed loop simulated, one core | {_fmt(loop, ' samples/s')} | a 10 s run "
            f"at 1 kHz in {_fmt(loop and 1e4 / loop * 1e3, ' ms')} | a Python loop over the "
            f"same step: {_fmt(python, ' samples/s')} "
            f"({_fmt(r.get('closed_loop_vs_python_loop'))}× slower) |",
            f"| the closed loop, all cores | "
            f"{_fmt(r['closed_loop_samples_per_s_parallel'], ' samples/s')} | Monte Carlo seeds "
            "run on every core | the one-core figure above |",
            f"| the slave's MLE (`estimate`), {r['mle_samples']} samples | "
            f"{_fmt(mle, ' samples/s')} | a 20 s record estimated in "
            f"{_fmt(mle and RECORD_SAMPLES / mle * 1e3, ' ms')} | IPOPT on the same "
            f"likelihood: {_fmt(r['nlp_seconds'], ' s')} |"]
    for row in (r.get("scaling") or {}).get("rows", []):
        if row.get("psi_to_aba_python") is not None:
            rows.append(f"| {row['model']}: forward dynamics, M, psi_jac from Python | "
                        f"{_fmt(row['psi_to_aba_python'])}×, {_fmt(row['M_to_crba_python'])}×, "
                        f"{_fmt(row['psi_jac_to_aba_derivatives_python'])}× Pinocchio's time "
                        "| below 1: faster than Pinocchio | Pinocchio's aba, crba, "
                        "computeABADerivatives |")
            rows.append(f"| {row['model']}: the joint-torque regressor from Python | "
                        f"{_fmt(row.get('regressor_to_pin_regressor_python'))}× Pinocchio's "
                        "time (ours with the friction columns) | below 1: faster than "
                        "Pinocchio | Pinocchio's computeJointTorqueRegressor |")
    return rows


def section_performance(report, ctx: ReportContext) -> None:
    from itogen.runtime.bench.run import run_bench
    from itogen.runtime.bench.scaling import plot_scaling

    saved = ctx.out / "bench.json"
    if saved.is_file():
        r, source = json.loads(saved.read_text()), f"`{saved.name}` (a full `itogen bench`)"
    else:
        # The scaling rows generate and compile arms cold (~45 s here): `itogen bench` has them.
        r = run_bench(quick=True, progress=ctx.progress, scaling=False)
        source = ("`itogen bench --quick` without the scaling rows (`itogen bench --out "
                  f"{ctx.out}` before `itogen reproduce` puts the full run, planar arms "
                  "n = 2…7, UR5 and Panda beside Pinocchio, here)")
    missed = [goal for goal, met in r["goals"].items() if met is False]
    m = r["machine"]
    report.add("Performance", f"""
How fast the generated code runs, from {source}, on {m['cpu']} ({m['cores']} cores,
{m['compiler']}, casadi {m['casadi']}). Each figure is the median of repeated runs beside its
anchor measured in the same run: the times are this machine's, the ratios are what carries to
another machine.

{chr(10).join(figure_rows(r))}

Of the project's speed and size targets (`itogen bench --json`'s `goals`, targets for a 3×
slower machine checked as this machine's time × 3), {sum(v is True for v in r['goals'].values())}
of {len(r['goals'])} are met here{'; not met: ' + ', '.join(missed) if missed else ''}.
{_scaling(r, ctx, plot_scaling)}""")


def _scaling(r: dict, ctx: ReportContext, plot_scaling) -> str:
    """The scaling rows and the flat baseline of a full bench (nothing for a quick one)."""
    if not r.get("scaling"):
        return ""
    sc = r["scaling"]
    figure = plot_scaling(sc, ctx.out / "figures" / "scaling.png")
    b = sc["baseline"]
    pairs = [(f"{_fmt(b.get('flat_' + k))} flat vs {_fmt(b.get('structured_' + k))} "
              f"generated") for k in ("control_step_machine_instructions",
                                      "closed_loop_machine_instructions_per_sample",
                                      "control_step_ns", "closed_loop_samples_per_s")]
    return f"""
### Scaling with the number of joints

What a bigger robot costs: planar arms (0.3 m, 1 kg links), each generated, compiled cold and
timed in this run. Instruction counts are the flat SX form's (machine-independent); bytes are
the whole generated folder; seconds and ns are this machine's.

{_scaling_table(sc)}

![scaling](figures/{figure.name})

What the structure of the generated code buys, in the same run: the Phantom's
`control_step_lyapunov` and closed loop as one flat function (every kernel inlined, Φ exact)
against the generated form. Valgrind machine instructions per control step: {pairs[0]}; per
closed-loop sample: {pairs[1]}. Timed: {pairs[2]} ns per step; {pairs[3]} samples/s.
"""
