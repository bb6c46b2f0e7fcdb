"""``itogen check``: every capability's checks, in the capability table's order (each
capability's checks live beside it; this module only lists and runs them)."""

from __future__ import annotations

from collections.abc import Callable, Mapping

from itogen.runtime.capabilities import check_groups
from itogen.runtime.core.checks import Check, run
from itogen.runtime.core.memo import Memo


def all_checks(*, quick: bool = False, memo: Memo | None = None) -> list[Callable[[], Check]]:
    """Every check in the table's order; ``quick`` leaves out the Monte Carlo and Chapter 5
    ones (the latter compile ~6 MB of C on first use). The checks that share a computation
    share it through ``memo`` (the run's; without one, a memo of this list's)."""
    memo = Memo() if memo is None else memo
    return [c for group in check_groups(quick=quick, memo=memo).values() for c in group]


def run_checks(progress: Callable[[str], None] | None = None, *, quick: bool = False,
               urdf: str | None = None, urdf_options: Mapping | None = None,
               bar: bool = False) -> list[Check]:
    """Run every check (those of a URDF's model when ``urdf`` is given, built with
    ``urdf_options``: ``lock``, ``fix_inertia``); a check that raises is reported as failed,
    not propagated. The checks share a memo of this run's."""
    from itogen.runtime.model.checks_urdf import urdf_checks

    checks = (urdf_checks(urdf, **(urdf_options or {})) if urdf
              else all_checks(quick=quick, memo=Memo()))
    return run(checks, progress, bar=bar)
