"""``itogen sensitivity``'s result object: the JSON document it gives is the one the command
printed before it was an object (keys, their order, values), and a memo computes a case once."""

from __future__ import annotations

import dataclasses
import json

import pytest

from itogen.runtime.core.memo import Memo
from itogen.runtime.sensitivity import run
from itogen.runtime.sensitivity.result import SensitivityResult
from tests.report.results import sensitivity_result

#: The keys of ``itogen sensitivity --json`` before the result was a dataclass (commit a45017c),
#: where the bounds are defined (fixed gains) …
DEFINED = ["scenario", "law", "model", "model_folder", "perturbation", "mse_predicted", "terms",
           "X2_method", "bound_constants", "mse_monte_carlo", "prediction_over_monte_carlo",
           "grad_check_max_rel_error", "parameters", "A_printed_vs_exact_rel",
           "A_printed_max_real_eigenvalue", "A_exact_alpha0", "A_exact_norm_max",
           "f_norm_median", "prediction_valid", "not_defined", "bounds_printed_d",
           "bounds_corrected_d", "bound_printed", "bound_terms", "bound_terms_each",
           "bound_holds", "delta_A_norm", "delta_theta_norm", "phi_norm_exceeds_exp",
           "phi_norm_check", "X2_linearity", "rest_linearisation", "worst_case"]
#: … and where they are not (the lyapunov law): no δA, δθ, the bounds' keys in another order.
UNDEFINED = [*DEFINED[:DEFINED.index("bounds_printed_d")], "bound_printed", "bound_terms",
             "bound_terms_each", "bound_holds", "bounds_printed_d", "bounds_corrected_d",
             "phi_norm_exceeds_exp", "phi_norm_check", "X2_linearity", "rest_linearisation",
             "worst_case"]


def test_the_document_has_the_keys_in_the_order_it_had():
    defined = sensitivity_result(delta_A_norm=0.5, delta_theta_norm=0.1, bound_terms=1.0)
    assert list(defined.as_dict()) == DEFINED
    assert list(dataclasses.replace(defined, figure="f.png").as_dict()) == [*DEFINED, "figure"]
    assert list(sensitivity_result(worst_case=None).as_dict()) == UNDEFINED


def test_the_document_is_the_fields_values():
    r = sensitivity_result(scenario="test-a", law="fixed", delta_A_norm=0.5,
                           terms={"X1": 1.0, "X2": 2.0}, not_defined={"x": "why"})
    document = r.as_dict()
    assert all(document[k] is getattr(r, k) for k in document)
    assert json.loads(json.dumps(document)) == document


@pytest.fixture
def computed(monkeypatch):
    """run._compute counted, returning a result with bounds (so a figure would be drawn)."""
    calls = []

    def compute(scenario, law, trials, progress, campaign, urdf, urdf_options, memo):
        calls.append((scenario, law, trials, memo))
        return (sensitivity_result(scenario=scenario, law=law, delta_A_norm=0.5,
                                   not_defined={}), None, None, None)

    monkeypatch.setattr(run, "_compute", compute)
    return calls


def test_one_memo_computes_a_case_once_and_two_memos_share_nothing(computed):
    memo, other = Memo(), Memo()
    first = run.run_sensitivity("test-a", law="fixed", trials=4, memo=memo)
    again = run.run_sensitivity("test-a", law="fixed", trials=4, memo=memo)
    run.run_sensitivity("test-a", law="fixed", trials=5, memo=memo)      # another case
    assert len(computed) == 2 and again == first and computed[0][3] is memo
    run.run_sensitivity("test-a", law="fixed", trials=4, memo=other)
    run.run_sensitivity("test-a", law="fixed", trials=4)                  # a memo of its own
    run.run_sensitivity("test-a", law="fixed", trials=4)
    assert len(computed) == 5 and computed[2][3] is other


def test_a_campaign_computes_anew_and_a_caller_cannot_change_the_memo(computed):
    memo = Memo()
    first = run.run_sensitivity("test-a", law="fixed", trials=4, memo=memo)
    first.not_defined["figure"] = "changed by a caller"
    assert run.run_sensitivity("test-a", law="fixed", trials=4, memo=memo).not_defined == {}
    run.run_sensitivity("test-a", law="fixed", trials=4, memo=memo,
                        campaign={"executor": "serial"})
    assert len(computed) == 2


def test_the_result_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        sensitivity_result().law = "lyapunov"
    assert dataclasses.is_dataclass(SensitivityResult)
