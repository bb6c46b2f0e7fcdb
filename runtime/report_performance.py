"""The performance section of ``report.md``, from ``itogen bench --quick``."""

from __future__ import annotations


def section_performance(report, ctx: dict) -> None:
    from runtime.bench import run_bench

    r = run_bench(quick=True, progress=False)
    rows = ["| figure | value | baseline (same run) |", "|---|---|---|"]

    def fmt(v, unit=""):
        return "not measured" if v is None else f"{v:.3g}{unit}"

    rows += [
        f"| control_step_lyapunov, C loop | {fmt(r['control_step_ns'], ' ns')} | "
        f"CasADi call from Python {fmt(r['python_vm_call_us'], ' µs')}, numpy step "
        f"{fmt(r['numpy_step_us'], ' µs')} |",
        f"| closed loop, one core | {fmt(r['closed_loop_samples_per_s'], ' samples/s')} | "
        f"Python loop {fmt(r['python_loop_samples_per_s'], ' samples/s')} "
        f"(ratio {fmt(r.get('closed_loop_vs_python_loop'))}) |",
        f"| closed loop, all cores | {fmt(r['closed_loop_samples_per_s_parallel'], ' samples/s')}"
        " | |",
        f"| MLE `ls`, {r['mle_samples']} samples | {fmt(r['mle_samples_per_s'], ' samples/s')} | "
        f"IPOPT on the same: {fmt(r['nlp_seconds'], ' s')} |",
    ]
    goals = "\n".join(f"- {goal}: {'met' if met else 'missed' if met is False else 'not measured'}"
                      for goal, met in r["goals"].items())
    m = r["machine"]
    report.add("Performance (`itogen bench --quick`)", f"""
Machine: {m['cpu']}, {m['cores']} cores, {m['compiler']}, casadi {m['casadi']}. Quick runs:
medians of {3} repeats, fewer samples than `itogen bench` (see its JSON for the full figures).

{chr(10).join(rows)}

Goals of the performance issue (quick figures):
{goals}
""")
