"""Capability results made by hand for the report's tests: every field given, the ones a test
does not name empty."""

from __future__ import annotations

import dataclasses

from itogen.runtime.estimation.report import EstimationResults
from itogen.runtime.sensitivity.result import SensitivityResult


def _empty(kind: type, given: dict):
    """``kind`` with the fields of ``given`` and the rest None (or empty for a container)."""
    values = {}
    for f in dataclasses.fields(kind):
        if f.name in given:
            values[f.name] = given[f.name]
        elif f.default is not dataclasses.MISSING:
            values[f.name] = f.default
        else:
            values[f.name] = {"dict": {}, "list": []}.get(str(f.type).split(" ")[0])
    unknown = set(given) - {f.name for f in dataclasses.fields(kind)}
    assert not unknown, f"{kind.__name__} has no field {unknown}"
    return kind(**values)


def sensitivity_result(**given) -> SensitivityResult:
    return _empty(SensitivityResult, given)


def estimation_results(**given) -> EstimationResults:
    return _empty(EstimationResults, given)
