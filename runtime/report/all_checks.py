"""``itogen check``: every capability's checks, in the capability table's order (each
capability's checks live beside it; this module only lists and runs them)."""

from __future__ import annotations

from collections.abc import Callable, Mapping

from itogen.runtime.capabilities import check_groups
from itogen.runtime.core.checks import Check, run


def all_checks(*, quick: bool = False) -> list[Callable[[], Check]]:
    """Every check in the table's order; ``quick`` leaves out the Monte Carlo and Chapter 5
    ones (the latter compile ~6 MB of C on first use)."""
    return [c for group in check_groups(quick=quick).values() for c in group]


def run_checks(progress: Callable[[str], None] | None = None, *, quick: bool = False,
               urdf: str | None = None, urdf_options: Mapping | None = None,
               bar: bool = False) -> list[Check]:
    """Run every check (those of a URDF's model when ``urdf`` is given, built with
    ``urdf_options``: ``lock``, ``fix_inertia``); a check that raises is reported as failed,
    not propagated."""
    from itogen.runtime.model.checks_urdf import urdf_checks

    checks = urdf_checks(urdf, **(urdf_options or {})) if urdf else all_checks(quick=quick)
    return run(checks, progress, bar=bar)
