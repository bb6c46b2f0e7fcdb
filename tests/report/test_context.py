"""The report's context: typed results under each capability's name, which the finders read."""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest

from itogen.runtime.capabilities import report_sections
from itogen.runtime.core.checks import claim
from itogen.runtime.model.report import ModelResults
from itogen.runtime.report.context import MissingDataError, ReportContext
from itogen.runtime.report.finders import CONTRADICTED, FINDERS, REPRODUCED, _check, _get
from itogen.runtime.sensitivity.report import SensitivityResults
from tests.report.results import sensitivity_result


def _ctx(**given) -> ReportContext:
    return ReportContext(quick=False, out=Path("/nonexistent"), **given)


def test_a_capability_keeps_its_results_under_its_name():
    ctx = _ctx()
    with pytest.raises(MissingDataError, match="model"):
        ctx.result("model")
    ctx.put("model", ModelResults(m11_negative=None, m11_min=0.1))
    assert ctx.result("model").m11_min == 0.1
    parts = ctx.setdefault("sensitivity", SensitivityResults())
    assert ctx.setdefault("sensitivity", SensitivityResults()) is parts
    with pytest.raises(ValueError, match="not a capability of the table"):
        ctx.put("m11", {})


def test_the_finders_read_fields_and_entries_and_say_what_is_missing():
    ctx = _ctx()
    with pytest.raises(MissingDataError, match="^sensitivity$"):
        FINDERS["eq-5.9"](ctx)
    fixed = sensitivity_result(A_printed_max_real_eigenvalue=3.0, A_exact_alpha0=9.4,
                               bound_constants={"d": 433.0})
    ctx.put("sensitivity", SensitivityResults(by_law={"fixed": fixed}))
    assert _get(ctx, "sensitivity", "by_law", "fixed", "bound_constants", "d") == 433.0
    assert FINDERS["eq-5.9"](ctx).status == CONTRADICTED
    with pytest.raises(MissingDataError, match="sensitivity/by_law/lyapunov"):
        _get(ctx, "sensitivity", "by_law", "lyapunov", "terms")
    with pytest.raises(MissingDataError, match="sensitivity/urdf/terms"):
        _get(ctx, "sensitivity", "urdf", "terms")          # None: that section did not run
    ctx.put("model", ModelResults(m11_negative=None, m11_min=0.1))
    assert FINDERS["claim-3.2-m-spd"](ctx).status == REPRODUCED


def test_the_finders_read_the_checks_of_the_context():
    ctx = _ctx(checks=[claim("phantom_N_equals_thesis_4.6_4.7", "max relative error", 1e-16,
                             "≤", 1e-12, "")])
    assert _check(ctx, "phantom_N_equals_thesis_4.6_4.7").passed
    assert FINDERS["eq-4.6"](ctx).status == REPRODUCED
    with pytest.raises(MissingDataError, match="check mle_nlp_equals_ls"):
        FINDERS["eq-6.29"](ctx)


def test_every_section_takes_the_report_and_its_context():
    for label, section in report_sections():
        assert list(inspect.signature(section).parameters) == ["report", "ctx"], label
