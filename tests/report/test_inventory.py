"""The report's inventory of thesis results: every row has a finder, statuses come from the
run's data, and a row without a status makes ``itogen reproduce`` fail."""

from __future__ import annotations

from pathlib import Path

import pytest

from itogen.runtime.control.report import ControlResults
from itogen.runtime.report.context import ReportContext
from itogen.runtime.report.document import Report, anchor
from itogen.runtime.report.finders import (
    CONTRADICTED,
    FINDERS,
    NOT_APPLICABLE,
    NOT_RUN,
    REPRODUCED,
    STATUSES,
)
from itogen.runtime.report.inventory import inventory, missing_status, table
from itogen.runtime.report.summary import section_inventory
from itogen.runtime.report.thesis_results import THESIS_RESULTS
from itogen.runtime.sensitivity.report import SensitivityResults
from tests.report.results import estimation_results, sensitivity_result


def _ctx(**results) -> ReportContext:
    ctx = ReportContext(quick=False, out=Path("/nonexistent"))
    for name, result in results.items():
        ctx.put(name, result)
    return ctx


def test_every_thesis_result_has_a_finder():
    assert sorted(r.key for r in THESIS_RESULTS if r.key not in FINDERS) == []
    assert set(FINDERS) <= {r.key for r in THESIS_RESULTS}


def test_quick_run_without_data_says_not_run_and_never_lacks_a_status():
    rows = inventory(ReportContext(quick=True, out=Path("/nonexistent")))
    assert missing_status(rows) == []
    statuses = {r.finding.status for r in rows}
    assert statuses <= {NOT_RUN, NOT_APPLICABLE}
    assert NOT_RUN in statuses
    # Not applicable only for diagrams, photographs and inputs, each with its reason.
    assert all(r.finding.reason for r in rows if r.finding.status == NOT_APPLICABLE)


def test_full_run_without_data_has_rows_without_status_and_the_section_says_so():
    ctx = _ctx()
    report = Report("t")
    section_inventory(report, ctx)
    assert ctx.inventory_missing, "missing data in a full run must leave rows without status"
    assert ctx.inventory is not None and len(ctx.inventory) == len(THESIS_RESULTS)
    assert "**missing**" in report.markdown()


def _control_ctx(diverged: int):
    return _ctx(control=ControlResults(
        results={(sc, "thesis (cd-ekf)"): {"diverged": diverged, "seeds": 5}
                 for sc in ("test-a", "test-b")},
        best={}, sweep=[(1e2, diverged, 5), (1e6, diverged, 5)], seeds=5, run_stats={},
        r_var={}, velocity={}, table_4_3={}))


@pytest.mark.parametrize(("diverged", "status"), [(5, CONTRADICTED), (0, REPRODUCED)])
def test_thesis_law_status_follows_the_runs(diverged, status):
    finding = FINDERS["claim-3.4-law-tracks"](_control_ctx(diverged))
    assert finding.status == status
    assert f"{2 * diverged}/10 runs" in finding.finds


@pytest.mark.parametrize(("ratio", "status"), [(109.0, CONTRADICTED), (0.9, REPRODUCED)])
def test_phi_norm_assumption_status_follows_the_measured_ratio(ratio, status):
    fixed = sensitivity_result(
        phi_norm_check={"worst_ratio": ratio, "at_lag_s": 0.005, "holds_printed": ratio <= 1},
        bound_constants={"d": 433.0}, A_exact_alpha0=9.4)
    ctx = _ctx(sensitivity=SensitivityResults(by_law={"fixed": fixed}))
    assert FINDERS["claim-5.5-alpha0"](ctx).status == status


@pytest.mark.parametrize(("rho", "nsr", "status"), [(1.000037, None, CONTRADICTED),
                                                    (0.99, 0.004, REPRODUCED)])
def test_noise_to_signal_status(rho, nsr, status):
    ctx = _ctx(estimation=estimation_results(stability={
        "noise_to_signal": {"ch6": nsr, "ch6-long": 0.0055},
        "spectral_radius": {"ch6": rho, "ch6-long": 0.99994},
        "noise_to_signal_measured": {"ch6-long": 0.0075}}))
    assert FINDERS["claim-6.7.2-nsr"](ctx).status == status


def test_force_bound_is_two_n_squared():
    """Σ‖Ŵ − W‖² = (κ − κ̂)ᵀJ₀(κ − κ̂)/σ² has mean ≥ tr(J₀ J₀⁻¹) = 2n²."""
    ctx = _ctx(estimation=estimation_results(n=2, records=[{"samples": 20_000}],
                                             force_20s={"rms_error": 0.02}))
    finding = FINDERS["claim-6.7.3-force-bound"](ctx)
    assert "= 8 " in finding.finds
    assert f"{0.02**2 * 2 * 19_998:.3g}" in finding.finds


def test_eq_5_29_is_checked_on_the_perturbation():
    fixed = sensitivity_result(perturbation={"gain_scale": 1.1})
    finding = FINDERS["eq-5.29"](_ctx(sensitivity=SensitivityResults(by_law={"fixed": fixed})))
    assert finding.status == REPRODUCED


def test_table_has_a_row_per_result_and_valid_statuses():
    rows = inventory(ReportContext(quick=True, out=Path("/nonexistent")))
    text = table(rows)
    assert text.count("\n") == len(THESIS_RESULTS) + 1
    assert all(r.finding.status in STATUSES + (NOT_RUN,) for r in rows)


def test_anchor_is_githubs():
    assert anchor("Thesis results, one by one") == "#thesis-results-one-by-one"
    assert anchor("Checks (`itogen check`)") == "#checks-itogen-check"
