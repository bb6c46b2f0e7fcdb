"""The report's context: typed results under each capability's name, which the finders read; the
checks that the report runs are given its memo."""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest

from itogen.runtime.capabilities import check_groups, report_sections
from itogen.runtime.core.checks import claim
from itogen.runtime.core.memo import Memo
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
    assert _ctx().memo is not ctx.memo            # each run its own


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


def test_the_checks_the_report_lists_are_given_its_memo(monkeypatch):
    from itogen.runtime.sensitivity import run

    asked = []

    def run_sensitivity(*args, memo, **kwargs):
        asked.append(memo)
        return sensitivity_result(
            grad_check_max_rel_error=1e-9, mse_predicted=1.0,
            mse_monte_carlo={"mean": 1.0, "std_of_mean": 0.1, "trials": 40},
            bounds_printed_d={"d": 8, "sum": 2.0, "printed_5_28": 3.0, "holds_terms": True,
                              "holds_5_28": True},
            bounds_corrected_d={"d": 400, "sum": 2.0, "printed_5_28": 3.0, "ratio_terms": 2.0,
                                "holds_terms": True, "holds_5_28": True},
            bound_constants={"alpha0": 9.4},
            worst_case={"mse_predicted": 1.2, "mse_simulated": 1.2, "box_position": [1.0],
                        "mse_simulated_std_of_mean": 0.1, "mse_nominal_predicted": 1.0})

    monkeypatch.setattr(run, "run_sensitivity", run_sensitivity)
    memo = Memo()
    checks = check_groups(memo=memo)["sensitivity"]
    assert [c().passed for c in checks] == [True] * 4
    assert asked == [memo] * 4
