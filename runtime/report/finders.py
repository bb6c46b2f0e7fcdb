"""The inventory's finders and what they find: a *finder* turns the run's data (the
:class:`~runtime.report.context.ReportContext` the report sections fill) into a
:class:`Finding` with a status, and registers itself for its thesis results with :func:`finds`
(the chapters' ``findings`` modules; :mod:`runtime.report.inventory` lists them)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

# MissingDataError is the finders' too: a finder raises it where its data was not produced.
from itogen.runtime.report.context import MissingDataError as MissingDataError
from itogen.runtime.report.context import ReportContext

REPRODUCED, QUALITATIVE, CONTRADICTED, NOT_APPLICABLE = (
    "reproduced", "qualitative", "contradicted", "not applicable")
STATUSES = (REPRODUCED, QUALITATIVE, CONTRADICTED, NOT_APPLICABLE)
#: A section that a quick reproduce leaves out: its rows say so instead of a status.
NOT_RUN = "not run"


@dataclass(frozen=True)
class Finding:
    finds: str
    status: str
    reason: str = ""


Finder = Callable[[ReportContext], Finding]
FINDERS: dict[str, Finder] = {}


def finds(*keys: str):
    """Register a finder for the thesis results ``keys``."""
    def register(f: Finder) -> Finder:
        for key in keys:
            FINDERS[key] = f
        return f
    return register


def not_applicable(reason: str, *keys: str) -> None:
    for key in keys:
        FINDERS[key] = lambda ctx, reason=reason: Finding("—", NOT_APPLICABLE, reason)


# -- data access ------------------------------------------------------------------------------


def _get(ctx: ReportContext, capability: str, *path):
    """What the sections of ``capability`` found, then along ``path``: a field of a dataclass
    by its name, an entry of a mapping or sequence by its key. :class:`MissingDataError`
    naming the path if a step of it was not produced."""
    value = ctx.result(capability)
    for key in path:
        try:
            if dataclasses.is_dataclass(value) and isinstance(key, str):
                value = getattr(value, key)
            else:
                value = value[key]
        except (AttributeError, KeyError, IndexError, TypeError):
            raise MissingDataError("/".join(map(str, (capability, *path)))) from None
    return value


def _check(ctx: ReportContext, name: str):
    for c in ctx.checks:
        if c.name == name:
            return c
    raise MissingDataError(f"check {name}")


def _verdict(ok: bool) -> str:
    return REPRODUCED if ok else CONTRADICTED
