"""A check row means one thing whatever the check: what was measured and its value, and what
it must be to pass (a row read ``sensitivity_bounds_5.24_5.28_hold | yes | 1.06e+12 | 1e+00``,
where "tolerance" 1 was in fact a lower bound, and "value" 1e-12 elsewhere was an error)."""

from __future__ import annotations

import math

import pytest

from itogen.runtime.core.checks import RELATIONS, claim
from itogen.runtime.model.checks import (
    check_phantom_printed_m11,
    check_phantom_thesis_N,
    check_planar2_closed_form,
)
from itogen.runtime.report.document import check_table


@pytest.mark.parametrize("value, relation, limit, also, passed", [
    (1e-13, "≤", 1e-12, {}, True), (2e-12, "≤", 1e-12, {}, False),
    (1.06e12, "≥", 1.0, {}, True), (1.0000001, ">", 1.0, {}, True),
    (1e-13, "≤", 1e-12, {"compiled": False}, False), (math.nan, "≤", 1.0, {}, False),
])
def test_a_claim_passes_exactly_when_its_value_meets_its_limit(value, relation, limit, also,
                                                               passed):
    c = claim("x", "max relative error", value, relation, limit, "", also=also)
    assert c.passed is passed
    assert c.required.startswith(f"{relation} {limit:.3g}")
    assert c.measured.startswith(f"max relative error {value:.3g}")
    if also and not passed:
        assert "(not: compiled)" in c.measured


def test_the_checks_rows_say_what_they_measure_and_what_they_require():
    checks = [check_phantom_thesis_N(), check_phantom_printed_m11(), check_planar2_closed_form()]
    for c in checks:
        assert c.measures and c.relation in RELATIONS
        assert c.passed == (RELATIONS[c.relation](c.value, c.tolerance)
                            and all(c.also.values()))
    table = check_table(checks).splitlines()
    assert table[0] == "| check | passed | measured | required to pass | detail |"
    printed = next(row for row in table if "phantom_printed_m11_inconsistent" in row)
    assert "| relative gap of N " in printed and "| > 1e-06 and the gap is" in printed
