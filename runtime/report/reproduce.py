"""``itogen reproduce``: run every implemented experiment and write ``report.md``.

Each step adds one section; later issues add theirs to :func:`steps`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from itogen.runtime.bench.report import section_performance
from itogen.runtime.control.report import section_control
from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.progress import Progress
from itogen.runtime.estimation.report import section_estimation
from itogen.runtime.force.report import section_force
from itogen.runtime.report.document import Report, check_table
from itogen.runtime.report.summary import section_inventory, section_summary
from itogen.runtime.sensitivity.report import section_sensitivity, section_sensitivity_urdf

Step = Callable[[Report, dict], None]


def section_equations(report: Report, ctx: dict) -> None:
    """Derived M and N in LaTeX (sympy, independent of the generated code)."""
    from itogen.symbolic.dynamics.models import load_model
    from itogen.symbolic.dynamics.printing import printable

    body = []
    names = ("phantom_omni", "phantom_omni_printed", "planar_arm_2")
    bar = Progress(len(names), "derive (sympy)", enabled=ctx.get("progress", False),
                   min_seconds=1.0)
    for name in names:
        bar.running(name)
        model = load_model(name)
        d = printable(model, numeric=False)
        body.append(f"**{name}** — {model.description}\n\n"
                    f"$$M(q) = {d.latex(d.M)}$$\n\n$$N(q, \\dot q) = {d.latex(d.N)}$$\n")
        bar.step()
    report.add("Derived equations (Euler–Lagrange, eq. 4.1)", "\n".join(body))


CHECKS_HEADING = "Checks (`itogen check`)"


#: Checks that run in the second process beside Chapter 6 (by name prefix): the estimation
#: checks, which share Chapter 6's Monte Carlo, and the generated-code equivalence, which
#: compiles and evaluates on its own. The rest run here.
ELSEWHERE = ("generated_equals_vm",)


def section_checks(report: Report, ctx: dict) -> None:
    """The checks that run here; :func:`section_chapter6_joined` adds the others and writes
    this section's table, in ``itogen check``'s order."""
    from itogen.runtime.checks import all_checks
    from itogen.runtime.core.checks import run

    checks = all_checks(quick=ctx["quick"])
    here = [k for k, c in enumerate(checks) if not _elsewhere(c)]
    results = run([checks[k] for k in here], bar=ctx.get("progress", False))
    ctx["check_slots"] = dict(zip(here, results))
    ctx["checks"] = results
    ctx["checks_at"] = len(report.sections)


def _elsewhere(check) -> bool:
    """Runs in the second process: an estimation check or one of :data:`ELSEWHERE`."""
    return (check.__module__ == "itogen.runtime.estimation.checks"
            or getattr(check, "__name__", "").startswith(ELSEWHERE))


def _checks_table(report: Report, ctx: dict, elsewhere: dict) -> None:
    slots = {**ctx.pop("check_slots"), **elsewhere}
    checks = [slots[k] for k in sorted(slots)]
    ctx["checks"] = checks
    passed = sum(c.passed for c in checks)
    skipped = " (quick run: the Monte Carlo checks were left out)" if ctx["quick"] else ""
    report.add(CHECKS_HEADING, f"{passed} of {len(checks)} checks pass{skipped}.\n\n"
               f"{check_table(checks)}", at=ctx["checks_at"])


def chapter6_job(out: str, quick: bool):
    """In another process: the checks that :func:`_elsewhere` picks, then the Chapter 6
    section. Returns ({index in itogen check's list: Check}, the section's (heading, body)
    pairs, ``ctx["estimation"]``)."""
    from itogen.runtime.checks import all_checks
    from itogen.runtime.core.checks import run

    checks = all_checks(quick=quick)
    away = [k for k, c in enumerate(checks) if _elsewhere(c)]
    results = dict(zip(away, run([checks[k] for k in away])))
    part = Report("chapter 6")
    ctx = {"quick": quick, "out": Path(out), "checks": list(results.values()),
           "progress": False}
    section_estimation(part, ctx)
    return results, part.sections, ctx["estimation"]


def section_chapter6_joined(report: Report, ctx: dict) -> None:
    """Wait for :func:`chapter6_job` and add its checks and section."""
    checks, sections, estimation = ctx.pop("chapter6").results()[0]
    _checks_table(report, ctx, checks)
    for heading, body in sections:
        report.add(heading, body)
    ctx["estimation"] = estimation


def figures_joined(report: Report, ctx: dict) -> None:
    """Wait for the figures that earlier steps left rendering in ``ctx["background"]``
    (Chapter 4's: they render while Chapters 5 and 6 compute); the inventory looks for them."""
    for drawing in ctx.pop("background", []):
        drawing.results()


def section_m11_finding(report: Report, ctx: dict) -> None:
    """The printed m11 (4.4) against N1, N3 (4.6–4.7), and where M(q) is indefinite."""
    from itogen.runtime.core.loader import load

    gen = load("phantom_omni")
    q3 = np.linspace(-np.pi, np.pi, 20001)
    m11 = np.array(gen.M.map(q3.size)(np.vstack([np.zeros_like(q3), q3]),
                                      gen.theta_nominal))[0, 0::2]
    negative = q3[m11 <= 0]
    printed = next(c for c in ctx["checks"] if c.name == "phantom_printed_m11_inconsistent")
    span = (f"m11(q3) ≤ 0 for q3 ∈ [{negative.min():.3f}, {negative.max():.3f}] rad "
            f"(minimum {m11.min():.3g} kg·m²)" if negative.size else "m11 > 0 everywhere")
    ctx["m11"] = {"negative": [float(negative.min()), float(negative.max())] if negative.size
                  else None, "min": float(m11.min())}
    heading = "Finding: the thesis's m11 (eq. 4.4) does not produce its N1, N3 (eqs. 4.6–4.7)"
    report.add(heading, f"""
The printed m11 = α1 + α2 cos 2q3 + α3 sin 2q3 + **α4 cos q3 + α5 sin q3** does not give the
printed N: the Euler–Lagrange terms of that m11 differ from (4.6–4.7) by up to
{printed.value:.3g} of their magnitude at random states. The thesis's N1, N3 are exactly the
terms of m11 with **α4 sin q3 + α5 cos q3** (check `phantom_N_equals_thesis_4.6_4.7`), so that is
the default model (`phantom_omni`); `phantom_omni_printed` keeps the printed form. The gap is

- ΔN1 = √2 (α5 − α4) q̇1 q̇3 sin(q3 + π/4)
- ΔN3 = −(√2/2) (α5 − α4) q̇1² sin(q3 + π/4)

{printed.detail}.

With Table 4.2's nominal values, {span}: the model is only valid on part of the circle, so
itogen checks M(q) on q3 ∈ [−π/2, π/2] (q1 does not enter M).
""")


def steps() -> list[tuple[str, Step]]:
    return [
        ("derive", section_equations),
        ("checks", section_checks),
        ("m11 finding", section_m11_finding),
        ("chapter 4 control", section_control),
        ("chapter 5 sensitivity", section_sensitivity),
        ("chapter 5 on a URDF arm", section_sensitivity_urdf),
        ("chapter 6 estimation", section_chapter6_joined),
        ("force at a link", section_force),
        ("performance", section_performance),
        ("figures", figures_joined),
        ("inventory", section_inventory),
        ("summary", section_summary),
    ]


def reproduce(out_dir: str | Path, *, quick: bool = False, progress: bool = True) -> Path:
    """Run every step and write ``out_dir/report.md``; return its path."""
    from itogen.runtime.core.loader import load, prefetch
    from itogen.runtime.core.plots import Background

    report = Report("itogen — reproduction of the thesis's results (simulation)")
    ctx: dict = {"quick": quick, "out": Path(out_dir), "progress": progress}
    todo = steps()
    start = time.perf_counter()
    # Chapter 6 and its checks need nothing of the other steps: they run in a second process
    # (forked before any thread starts, with the core library compiled) while the rest runs
    # here; the two cores share the work.
    load("phantom_omni")
    ctx["chapter6"] = Background()
    ctx["chapter6"].submit(chapter6_job, str(out_dir), quick)
    bar = Progress(len(todo), "reproduce", enabled=progress)
    # Compile what the checks and Chapter 5 will need while the first steps run (the compiler
    # is single-threaded per file; the Chapter 5 file alone takes ~10 s). A quick run skips
    # Chapter 5 and its checks: it needs none of that library.
    prefetch("phantom_omni", () if quick else ("sensitivity", "sensitivity_adjoint"))
    seconds = {}
    for label, step in todo:
        bar.running(label)
        begin = time.perf_counter()
        step(report, ctx)
        seconds[label] = time.perf_counter() - begin
        bar.step()
    slowest = sorted(ctx.get("checks", []), key=lambda c: -c.seconds)[:5]
    report.add("Run", f"{'quick' if quick else 'full'} run, {time.perf_counter() - start:.1f} s "
               f"on this machine: " + ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items())
               + ". Slowest checks: " + ", ".join(f"`{c.name}` {c.seconds:.1f} s"
                                                  for c in slowest) + ".")
    ctx["seconds"] = seconds
    path = report.write(out_dir)
    if ctx.get("inventory_missing"):
        raise ItogenError(f"{path}: {len(ctx['inventory_missing'])} thesis results have no "
                          f"status: {', '.join(ctx['inventory_missing'])}")
    return path
