"""``itogen force``'s result object: the JSON document it gives is the summary the command
printed before it was an object (tests/test_pinned_numbers.py holds its values bit for bit)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from itogen.runtime.force.result import ForceResult

#: The keys of ``itogen force --json`` before the result was a dataclass (commit a45017c), in
#: their order; ``errors`` only for a record with its truth.
KEYS = ["model", "joints", "samples", "dt", "bag", "levels", "momentum_observer", "link",
        "model_error_floor", "friction", "contact", "timings_s"]


def _result(**given) -> ForceResult:
    values = {f.name: None for f in dataclasses.fields(ForceResult)}
    return ForceResult(**{**values, "model": "m", "joints": ["1"], "samples": 3, "dt": 0.001,
                          "levels": {"sigma_q": 1e-5}, **given})


def test_the_document_has_the_keys_it_had_in_their_order():
    assert list(_result().as_dict()) == KEYS
    assert list(_result(errors={"from_t": 0.1}).as_dict()) == [*KEYS, "errors"]


def test_the_series_stay_out_of_the_document():
    series = {"t": np.arange(3) * 0.001, "ekf": (np.zeros((3, 1)), np.ones((3, 1)))}
    r = _result(series=series)
    document = r.as_dict()
    assert "series" not in document and r.series is series
    assert document["levels"] is r.levels
    json.dumps(document, allow_nan=False)
