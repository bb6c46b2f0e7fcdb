"""The report's inventory: every thesis result of chapters 3–6 (``runtime.report.thesis_results``)
beside what this run found, with a status.

A *finder* (:mod:`runtime.report.finders`) turns the run's data (the
:class:`~runtime.report.context.ReportContext` the report sections fill) into a
:class:`~runtime.report.finders.Finding`; its status is computed from that data wherever the
thesis makes a claim that a number can confirm or refute. Only block
diagrams, photographs and the thesis's own inputs are *not applicable*, each with its reason. A
row whose finder is missing or fails has no status, and :func:`missing_status` names it
(``itogen reproduce`` fails on it).
"""

from __future__ import annotations

from dataclasses import dataclass

# The chapters' finders register themselves in FINDERS as they are imported.
import itogen.runtime.control.findings  # noqa: F401
import itogen.runtime.estimation.findings  # noqa: F401
import itogen.runtime.sensitivity.findings  # noqa: F401
from itogen.runtime.report.context import ReportContext
from itogen.runtime.report.finders import (
    FINDERS,
    NOT_RUN,
    STATUSES,
    Finding,
    MissingDataError,
)
from itogen.runtime.report.thesis_results import THESIS_RESULTS, ThesisResult

# -- the inventory ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Row:
    result: ThesisResult
    finding: Finding | None
    error: str = ""


def inventory(ctx: ReportContext) -> list[Row]:
    """Every thesis result with its finding; a finder that needs data this run did not produce
    gives status ``NOT_RUN`` in a quick run and no status otherwise."""
    rows = []
    for result in THESIS_RESULTS:
        finder = FINDERS.get(result.key)
        if finder is None:
            rows.append(Row(result, None, "no finder"))
            continue
        try:
            finding = finder(ctx)
        except MissingDataError as exc:
            if ctx.quick:
                finding = Finding("—", NOT_RUN, f"quick run: {exc} not computed")
            else:
                rows.append(Row(result, None, f"missing data: {exc}"))
                continue
        except Exception as exc:  # a finder's bug must show in the report, not end the run
            rows.append(Row(result, None, f"{type(exc).__name__}: {exc}"))
            continue
        rows.append(Row(result, finding))
    return rows


def missing_status(rows: list[Row]) -> list[str]:
    """Keys of the rows without a valid status."""
    return [r.result.key for r in rows
            if r.finding is None or r.finding.status not in STATUSES + (NOT_RUN,)]


def table(rows: list[Row]) -> str:
    lines = ["| location | the thesis states | itogen finds | status |", "|---|---|---|---|"]
    for r in rows:
        if r.finding is None:
            finds_, status = f"**no status** ({r.error})", "**missing**"
        else:
            finds_ = r.finding.finds
            status = r.finding.status + (f": {r.finding.reason}" if r.finding.reason else "")
        lines.append(f"| {r.result.location} | {r.result.states} | {finds_} | {status} |")
    return "\n".join(lines)


def counts(rows: list[Row]) -> dict:
    out = {s: 0 for s in STATUSES + (NOT_RUN, "missing")}
    for r in rows:
        out[r.finding.status if r.finding else "missing"] += 1
    return out
