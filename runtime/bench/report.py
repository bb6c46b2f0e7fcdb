"""The performance section of ``report.md``, from ``itogen bench --quick`` (or, when the output
folder holds a ``bench.json`` written by a full ``itogen bench --out DIR``, from that)."""

from __future__ import annotations

import json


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


def section_performance(report, ctx: dict) -> None:
    from itogen.runtime.bench.run import run_bench
    from itogen.runtime.bench.scaling import plot_scaling

    saved = ctx["out"] / "bench.json"
    if saved.is_file():
        r, source = json.loads(saved.read_text()), f"`{saved.name}` (a full `itogen bench`)"
    else:
        # The scaling rows generate and compile arms cold (~45 s here): `itogen bench` has them.
        r = run_bench(quick=True, progress=ctx.get("progress", False), scaling=False)
        source = ("`itogen bench --quick` without the scaling rows (`itogen bench --out "
                  f"{ctx['out']}` before `itogen reproduce` puts the full run, planar arms "
                  "n = 2…7, UR5 and Panda, here)")
    rows = ["| figure | value | baseline (same run) |", "|---|---|---|"]
    rows += [
        f"| control_step_lyapunov, C loop | {_fmt(r['control_step_ns'], ' ns')} | "
        f"CasADi call from Python {_fmt(r['python_vm_call_us'], ' µs')}, numpy step "
        f"{_fmt(r['numpy_step_us'], ' µs')} |",
        f"| closed loop, one core | {_fmt(r['closed_loop_samples_per_s'], ' samples/s')} | "
        f"Python loop {_fmt(r['python_loop_samples_per_s'], ' samples/s')} "
        f"(ratio {_fmt(r.get('closed_loop_vs_python_loop'))}) |",
        f"| closed loop, all cores | {_fmt(r['closed_loop_samples_per_s_parallel'], ' samples/s')}"
        " | |",
        f"| MLE `ls`, {r['mle_samples']} samples | {_fmt(r['mle_samples_per_s'], ' samples/s')} |"
        f" IPOPT on the same: {_fmt(r['nlp_seconds'], ' s')} |",
    ]
    goals = "\n".join(f"- {goal}: {'met' if met else 'missed' if met is False else 'not measured'}"
                      for goal, met in r["goals"].items())
    m = r["machine"]
    scaling = ""
    if r.get("scaling"):
        sc = r["scaling"]
        figure = plot_scaling(sc, ctx["out"] / "figures" / "scaling.png")
        b = sc["baseline"]
        pairs = [(f"{_fmt(b.get('flat_' + k))} flat vs {_fmt(b.get('structured_' + k))} "
                  f"generated") for k in ("control_step_machine_instructions",
                                          "closed_loop_machine_instructions_per_sample",
                                          "control_step_ns", "closed_loop_samples_per_s")]
        scaling = f"""
### Scaling with the number of joints

Planar arms (0.3 m, 1 kg links), each generated, compiled cold and timed in this run.
Instruction counts are the flat SX form's (machine-independent); bytes are the whole
generated folder; seconds and ns are this machine's.

{_scaling_table(sc)}

![scaling](figures/{figure.name})

Baseline in the same run — the Phantom's `control_step_lyapunov` and closed loop as one flat
function (every kernel inlined, Φ exact), against the generated (structured) form.
Valgrind machine instructions per control step: {pairs[0]}; per closed-loop sample:
{pairs[1]}. Timed: {pairs[2]} ns per step; {pairs[3]} samples/s.
"""
    report.add("Performance", f"""
From {source}. Machine: {m['cpu']}, {m['cores']} cores, {m['compiler']}, casadi {m['casadi']}.
Medians of repeated runs; compare ratios measured in one run, not absolute times across
machines.

{chr(10).join(rows)}

Goals of the performance issues (goals stated for the slower re-measuring machine are checked
as this machine's time × 3):
{goals}
{scaling}""")
