"""What the steps of ``itogen reproduce`` share (:class:`ReportContext`): the run's settings, its
memo, the checks and their results, the state :mod:`runtime.report.reproduce` schedules with,
and each capability's results under its name.

Every report section is ``function(report, ctx)`` with ``ctx`` a :class:`ReportContext`; the
inventory's finders (:mod:`runtime.report.finders`) read it. A capability keeps what its
sections found with :meth:`ReportContext.put` under its name in the capability table
(:mod:`runtime.capabilities`), as a dataclass of its own: a capability added later needs no
field here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from itogen.runtime.capabilities import capability_names
from itogen.runtime.core.memo import Memo

if TYPE_CHECKING:
    from itogen.runtime.core.checks import Check
    from itogen.runtime.core.plots import Background
    from itogen.runtime.report.inventory import Row

T = TypeVar("T")


class MissingDataError(LookupError):
    """The data a finder needs was not produced (a quick run skips that section)."""


@dataclass
class ReportContext:
    """The state of one ``itogen reproduce`` run, filled as its steps run.

    Attributes
    ----------
    quick : bool
        A quick run: shorter runs, and the sections a quick run leaves out say so.
    out : Path
        The output folder (``report.md``; the figures in ``out / "figures"``).
    progress : bool
        Show progress bars.
    memo : Memo
        What the run computes once: the checks and the sections that ask for the same results
        (Chapter 5's and Chapter 6's Monte Carlo) take them from it.
    checks : list of Check
        The checks' results, in ``itogen check``'s order once
        :func:`~runtime.report.reproduce.section_second_process_joined` has added the second
        process's (until then, this process's).
    checks_at : int
        Where the checks' section goes among the report's sections.
    pending_checks : dict of int to Check
        This process's check results by their index in ``itogen check``'s list, until the
        second process's join them.
    second_process : Background or None
        The second process (:data:`~runtime.report.reproduce.SECOND_PROCESS`), until joined.
    background : list of Background
        Figures rendering in another process, which the caller waits for before writing.
    results : dict of str to object
        Each capability's results under its name (:meth:`put`, :meth:`result`).
    inventory : list of Row or None
        The inventory's rows, once its section has run (the summary reads them).
    inventory_missing : list of str
        Keys of the thesis results without a status (``itogen reproduce`` fails on them).
    seconds : dict of str to float
        Each step's wall time [s], once the run is over.
    """

    quick: bool
    out: Path
    progress: bool = False
    memo: Memo = field(default_factory=Memo)
    checks: list[Check] = field(default_factory=list)
    checks_at: int = 0
    pending_checks: dict[int, Check] = field(default_factory=dict)
    second_process: Background | None = None
    background: list[Background] = field(default_factory=list)
    results: dict[str, Any] = field(default_factory=dict)
    inventory: list[Row] | None = None
    inventory_missing: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)

    def put(self, capability: str, result: Any) -> None:
        """Keep ``result`` as what the sections of ``capability`` (its name in the capability
        table) found."""
        self.results[_known(capability)] = result

    def setdefault(self, capability: str, result: T) -> T:
        """The results of ``capability``, ``result`` kept as them first if it has none (for a
        capability whose sections each fill a part of them)."""
        return self.results.setdefault(_known(capability), result)

    def result(self, capability: str) -> Any:
        """What the sections of ``capability`` found; :class:`MissingDataError` if they did
        not run (or kept nothing)."""
        try:
            return self.results[_known(capability)]
        except KeyError:
            raise MissingDataError(capability) from None


def _known(capability: str) -> str:
    if capability not in capability_names():
        raise ValueError(f"{capability!r} is not a capability of the table "
                         f"({', '.join(capability_names())})")
    return capability
