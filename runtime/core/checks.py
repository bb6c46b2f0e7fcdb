"""What every check is: one machine-checkable claim with its measured value and tolerance
(:class:`Check`), the relative error they use, and running a list of them."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class Check:
    """One claim: passed, the measured value, the tolerance it is held to, a sentence."""

    name: str
    passed: bool
    value: float
    tolerance: float
    detail: str
    seconds: float = math.nan      # how long the check took (set by :func:`run`)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["passed"] = bool(d["passed"])
        for key in ("value", "tolerance", "seconds"):  # JSON has no NaN
            d[key] = float(d[key]) if math.isfinite(d[key]) else None
        return d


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
            result = Check(label, False, math.nan, math.nan, f"raised {type(exc).__name__}: {exc}")
        result.seconds = time.perf_counter() - start
        if progress:
            progress(f"[{k}/{len(checks)}] {result.name}: {'ok' if result.passed else 'FAILED'}")
        results.append(result)
        display.step()
    display.close()
    return results
