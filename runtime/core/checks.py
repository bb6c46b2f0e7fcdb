"""What every check is: one machine-checkable claim — what it measures, the value, the limit
it is held to and how (:class:`Check`, made by :func:`claim`) — the relative error most of
them use, and running a list of them."""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from itogen.runtime.core.memo import Memo

#: How a check's value must compare with its limit to pass.
RELATIONS = {"≤": lambda v, lim: v <= lim, "<": lambda v, lim: v < lim,
             "≥": lambda v, lim: v >= lim, ">": lambda v, lim: v > lim}


@dataclass
class Check:
    """One claim: what was measured (``measures``), its ``value``, and the limit it is held to:
    it passes when ``value <relation> tolerance`` and every condition of ``also`` holds (a
    second requirement the claim makes, named: ``{"compiled": True}``). ``detail`` says the
    rest in a sentence. Build one with :func:`claim`."""

    name: str
    passed: bool
    value: float
    tolerance: float
    detail: str
    seconds: float = math.nan      # how long the check took (set by :func:`run`)
    relation: str = "≤"
    measures: str = ""
    also: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["passed"] = bool(d["passed"])
        for key in ("value", "tolerance", "seconds"):  # JSON has no NaN
            d[key] = float(d[key]) if math.isfinite(d[key]) else None
        d["also"] = {k: bool(v) for k, v in self.also.items()}
        return d

    @property
    def required(self) -> str:
        """``≤ 1e-12`` (and the side conditions): what the value must be to pass."""
        if not math.isfinite(self.tolerance):
            return "—"
        return " and ".join([f"{self.relation} {self.tolerance:.3g}", *self.also])

    @property
    def measured(self) -> str:
        """``max relative error 3.1e-16``: what was measured, and its value."""
        failed = [k for k, ok in self.also.items() if not ok]
        return (f"{self.measures} {self.value:.3g}".strip()
                + (f" (not: {', '.join(failed)})" if failed else ""))


def claim(name: str, measures: str, value: float, relation: str, limit: float, detail: str,
          *, also: dict | None = None) -> Check:
    """The :class:`Check` that ``value <relation> limit`` (and each condition of ``also``)."""
    value = float(value)
    also = {k: bool(v) for k, v in (also or {}).items()}
    passed = bool(math.isfinite(value) and RELATIONS[relation](value, limit)) and all(
        also.values())
    return Check(name, passed, value, float(limit), detail, relation=relation,
                 measures=measures, also=also)


def rel_error(a, b) -> float:
    """max |a − b| / max |b| over the finite entries; inf if a and b differ in which entries
    are not finite (NaN or ±inf must match exactly)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    finite = np.isfinite(b)
    if a.shape != b.shape or not np.array_equal(np.isfinite(a), finite) or not np.array_equal(
            a[~finite], b[~finite], equal_nan=True):
        return math.inf
    if not finite.any():
        return 0.0
    scale = max(float(np.abs(b[finite]).max()), np.finfo(float).tiny)
    return float(np.abs(a[finite] - b[finite]).max() / scale)


def with_memo(check: Callable[[Memo], Check], memo: Memo) -> Callable[[], Check]:
    """``check(memo)`` as the callable :func:`run` takes, under ``check``'s name and module: a
    check that shares what it computes with the run's other steps (a report section, the
    checks beside it) is given the run's memo when it is listed."""
    @functools.wraps(check)
    def bound() -> Check:
        return check(memo)

    return bound


def run(checks: list[Callable[[], Check]], progress: Callable[[str], None] | None = None, *,
        bar: bool = False) -> list[Check]:
    """Run ``checks`` in order; a check that raises is reported as failed, not propagated.
    ``progress`` gets a line per finished check; ``bar`` shows a bar naming the running one."""
    from itogen.runtime.core.progress import Progress

    results = []
    display = Progress(len(checks), "checks", enabled=bar, min_seconds=1.0)
    for k, check in enumerate(checks, 1):
        label = getattr(check, "__name__", "check")
        display.running(label)
        start = time.perf_counter()
        try:
            result = check()
        except Exception as exc:  # report, don't crash: `check` must print its table
            result = Check(label, False, math.nan, math.nan, f"raised {type(exc).__name__}: {exc}",
                           measures="raised")
        result.seconds = time.perf_counter() - start
        if progress:
            progress(f"[{k}/{len(checks)}] {result.name}: {'ok' if result.passed else 'FAILED'}")
        results.append(result)
        display.step()
    display.close()
    return results
