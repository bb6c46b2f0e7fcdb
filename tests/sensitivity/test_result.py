"""``itogen sensitivity``'s result object: the JSON document it gives is the one the command
printed before it was an object (keys, their order, values)."""

from __future__ import annotations

import dataclasses
import json

import pytest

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


def test_the_result_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        sensitivity_result().law = "lyapunov"
    assert dataclasses.is_dataclass(SensitivityResult)
