"""``itogen reproduce``: run every implemented experiment and write ``report.md``.

The checks run first; then each capability's sections, in the capability table's order
(:mod:`itogen.runtime.capabilities`); then the figures are joined and the inventory and the
summary written. A capability of :data:`SECOND_PROCESS` runs its checks and sections in a
second process beside the others. The steps share a
:class:`~runtime.report.context.ReportContext`, whose memo the checks are given too: a section
takes the Monte Carlo its checks ran.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from itogen.runtime.capabilities import CAPABILITIES, report_sections, resolve
from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.memo import Memo
from itogen.runtime.core.progress import Progress
from itogen.runtime.report.context import ReportContext
from itogen.runtime.report.document import Report, check_table
from itogen.runtime.report.summary import section_inventory, section_summary

Step = Callable[[Report, ReportContext], None]


CHECKS_HEADING = "Checks (`itogen check`)"


#: Capabilities whose checks and sections run in a second process, beside the rest: Chapter 6
#: needs nothing of the other steps, and its checks share its Monte Carlo.
SECOND_PROCESS = ("estimation",)
#: Other checks that run there too (by name prefix): the generated-code equivalence, which
#: compiles and evaluates on its own.
ELSEWHERE = ("generated_equals_vm",)


def section_checks(report: Report, ctx: ReportContext) -> None:
    """The checks that run here; :func:`section_second_process_joined` adds the others and writes
    this section's table, in ``itogen check``'s order."""
    from itogen.runtime.core.checks import run
    from itogen.runtime.report.all_checks import all_checks

    checks = all_checks(quick=ctx.quick, memo=ctx.memo)
    here = [k for k, c in enumerate(checks) if not _elsewhere(c)]
    results = run([checks[k] for k in here], bar=ctx.progress)
    ctx.pending_checks = dict(zip(here, results))
    ctx.checks = results
    ctx.checks_at = len(report.sections)


def _elsewhere(check) -> bool:
    """Runs in the second process: a check of :data:`SECOND_PROCESS` or one of
    :data:`ELSEWHERE`."""
    return (check.__module__.split(".")[2] in SECOND_PROCESS
            or getattr(check, "__name__", "").startswith(ELSEWHERE))


def _checks_table(report: Report, ctx: ReportContext, elsewhere: dict) -> None:
    slots = {**ctx.pending_checks, **elsewhere}
    ctx.pending_checks = {}
    checks = [slots[k] for k in sorted(slots)]
    ctx.checks = checks
    passed = sum(c.passed for c in checks)
    skipped = " (quick run: the Monte Carlo checks were left out)" if ctx.quick else ""
    report.add(CHECKS_HEADING, f"{passed} of {len(checks)} checks pass{skipped}.\n\n"
               f"{check_table(checks)}", at=ctx.checks_at)


def second_process_job(out: str, quick: bool):
    """In another process: the checks that :func:`_elsewhere` picks, then the sections of
    :data:`SECOND_PROCESS`, sharing a memo of their own. Returns ({index in itogen check's
    list: Check}, the sections' (heading, body) pairs, the results they kept by capability)."""
    from itogen.runtime.core.checks import run
    from itogen.runtime.report.all_checks import all_checks

    memo = Memo()
    checks = all_checks(quick=quick, memo=memo)
    away = [k for k, c in enumerate(checks) if _elsewhere(c)]
    results = dict(zip(away, run([checks[k] for k in away])))
    part = Report("second process")
    ctx = ReportContext(quick=quick, out=Path(out), memo=memo, checks=list(results.values()))
    for _, step in _steps_of(SECOND_PROCESS):
        step(part, ctx)
    return results, part.sections, {name: ctx.results[name] for name in SECOND_PROCESS
                                     if name in ctx.results}


def _steps_of(names) -> list[tuple[str, Step]]:
    """The report sections of the capabilities ``names``, in the table's order."""
    return [(label, resolve(ref)) for c in CAPABILITIES if c.name in names
            for label, ref in c.report]


def section_second_process_joined(report: Report, ctx: ReportContext) -> None:
    """Wait for :func:`second_process_job` and add its checks, sections and results."""
    checks, sections, results = ctx.second_process.results()[0]
    ctx.second_process = None
    _checks_table(report, ctx, checks)
    for heading, body in sections:
        report.add(heading, body)
    for name, result in results.items():
        ctx.put(name, result)


def figures_joined(report: Report, ctx: ReportContext) -> None:
    """Wait for the figures that earlier steps left rendering in ``ctx.background``
    (Chapter 4's: they render while Chapters 5 and 6 compute); the inventory looks for them."""
    drawings, ctx.background = ctx.background, []
    for drawing in drawings:
        drawing.results()


def steps() -> list[tuple[str, Step]]:
    """The checks, every capability's sections (those of :data:`SECOND_PROCESS` joined where
    the first of them would run), the figures, the inventory and the summary."""
    here = [(label, step) for label, step in report_sections()
            if step.__module__.split(".")[2] not in SECOND_PROCESS]
    joined = _steps_of(SECOND_PROCESS)
    if joined:
        first = next(k for k, (label, _) in enumerate(report_sections())
                     if label == joined[0][0])
        here.insert(first, (joined[0][0], section_second_process_joined))
    return [("checks", section_checks), *here, ("figures", figures_joined),
            ("inventory", section_inventory), ("summary", section_summary)]


def reproduce(out_dir: str | Path, *, quick: bool = False, progress: bool = True) -> Path:
    """Run every step and write ``out_dir/report.md``; return its path."""
    from itogen.runtime.core.loader import load, prefetch
    from itogen.runtime.core.plots import Background

    report = Report("itogen — reproduction of the thesis's results (simulation)")
    ctx = ReportContext(quick=quick, out=Path(out_dir), progress=progress)
    todo = steps()
    start = time.perf_counter()
    # The capabilities of SECOND_PROCESS and their checks run in a second process
    # (forked before any thread starts, with the core library compiled) while the rest runs
    # here; the two cores share the work.
    load("phantom_omni")
    ctx.second_process = Background()
    ctx.second_process.submit(second_process_job, str(out_dir), quick)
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
    slowest = sorted(ctx.checks, key=lambda c: -c.seconds)[:5]
    report.add("Run", f"{'quick' if quick else 'full'} run, {time.perf_counter() - start:.1f} s "
               f"on this machine: " + ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items())
               + ". Slowest checks: " + ", ".join(f"`{c.name}` {c.seconds:.1f} s"
                                                  for c in slowest) + ".")
    ctx.seconds = seconds
    path = report.write(out_dir)
    if ctx.inventory_missing:
        raise ItogenError(f"{path}: {len(ctx.inventory_missing)} thesis results have no "
                          f"status: {', '.join(ctx.inventory_missing)}")
    return path
