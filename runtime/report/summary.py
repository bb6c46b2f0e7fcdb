"""The report's one-screen summary (first) and its inventory of thesis results (last).

Both are written after every other section has run, from the data the sections left in the
report's context: the summary's list of what the thesis gets wrong is the inventory's *contradicted*
rows, each with its number.
"""

from __future__ import annotations

from itogen.runtime.report.context import ReportContext
from itogen.runtime.report.document import anchor
from itogen.runtime.report.finders import CONTRADICTED, NOT_RUN
from itogen.runtime.report.inventory import counts, inventory, missing_status, table

INVENTORY_HEADING = "Thesis results, one by one"


def section_inventory(report, ctx: ReportContext) -> None:
    rows = inventory(ctx)
    ctx.inventory = rows
    c = counts(rows)
    quick = (f" {c[NOT_RUN]} rows need sections a quick run leaves out." if c[NOT_RUN] else "")
    report.add(INVENTORY_HEADING, f"""
Every table, figure and checkable claim of the thesis's chapters 3–6, with what this run found
(numbers computed in this run, the sections above give the detail) and a status: *reproduced*
(the run confirms it), *qualitative* (compared in kind only, with the reason: simulation against
hardware, one record), *contradicted* (the run refutes it, by the number given) or *not
applicable* (a diagram, a photograph, an input), each with its reason.{quick}

{c['reproduced']} reproduced, {c['qualitative']} qualitative, {c['contradicted']} contradicted,
{c['not applicable']} not applicable, of {len(rows)}.

{table(rows)}
""")
    # `itogen reproduce` fails, after writing the report, when a row has no status.
    ctx.inventory_missing = missing_status(rows)


def _pair(values, scale=1.0) -> str:
    return " / ".join("—" if v is None else f"{scale * v:.3g}" for v in values)


def section_summary(report, ctx: ReportContext) -> None:
    """One screen at the top: what was reproduced, what the thesis gets wrong, which law wins,
    links to the sections."""
    rows = ctx.inventory
    c = counts(rows)
    checks = ctx.checks
    wrong: dict[str, list[str]] = {}     # one line per finding, with every location it answers
    for r in rows:
        if r.finding and r.finding.status == CONTRADICTED:
            wrong.setdefault(r.finding.finds, []).append(r.result.location)
    control = ctx.result("control")
    best = control.best
    lyap = control.results[("test-a", "lyapunov (cd-ekf)")]
    fixed = control.results[("test-a", "fixed (cd-ekf)")]
    velocity = control.velocity["test-a"]
    force = ctx.result("estimation").force_20s
    ratio = [lp / ekf for lp, ekf in zip(velocity["encoder_lowpass"]["rms_steady"],
                                         velocity["ekf"]["rms_steady"])]
    links = " · ".join(f"[{heading.split(':')[0]}]({anchor(heading)})"
                       for heading, _ in report.sections)
    report.add("Summary", f"""
A simulation of the thesis's experiments on its own Phantom Omni model (not its hardware).
{sum(ch.passed for ch in checks)} of {len(checks)} checks pass. Of the thesis's {len(rows)} tables,
figures and claims in chapters 3–6, **{c['reproduced']} are reproduced, {c['qualitative']}
compared qualitatively, {c['contradicted']} contradicted** and {c['not applicable']} not
applicable ([inventory]({anchor(INVENTORY_HEADING)})).

**Reproduced, and how closely.** The derivation of M, N and the Jacobians, the gain problem
(3.26) against IPOPT, and the exact MLE (6.29) agree with independent computations to round-off;
the EKF's velocity error is {min(ratio):.1f}–{max(ratio):.1f}× smaller than the workbook's
low-pass differentiator's (Test A); the environment force estimate correlates with the true
force to {min(force['correlation']):.4f}; simulated RMS tracking errors of
the stable laws are below the thesis's hardware Table 4.4.

**What the thesis gets wrong** (each row of the inventory marked *contradicted*):

{chr(10).join(f"- **{'; '.join(where)}** — {text}" for text, where in wrong.items())}

**Which law wins.** {best['text']}. The thesis's law (3.30) as printed diverges. Its
Lyapunov-weighted repair tracks Test A to {_pair(lyap['rms_position']['mean'], 1e3)}
mrad but its gains change by
{lyap['chatter_gain']['mean']:.3g} (‖Δ[Kp Kd]‖_F) per sample and its
torque by {_pair(lyap['chatter_torque']['mean'])} N·m per sample (fixed gains:
{_pair(fixed['chatter_torque']['mean'])} N·m): the
fixed computed-torque gains of the same energy are the law to put on hardware.

Sections: {links}
""", at=0)
