"""What a run computes once is kept in a memo its caller owns: two memos share nothing, a check
bound to one keeps its name, and a Monte Carlo's records share a master computed once."""

from __future__ import annotations

import numpy as np
import pytest

import itogen
from itogen.runtime.core.checks import claim, with_memo
from itogen.runtime.core.memo import Memo
from itogen.runtime.core.records import master_motion, simulate_record
from itogen.runtime.core.scenario import load_scenario


def test_a_memo_computes_each_key_once_and_two_memos_share_nothing():
    calls = []

    def compute(value):
        def run():
            calls.append(value)
            return [value]
        return run

    one, two = Memo(), Memo()
    first = one.get(("job", 1), compute(1))
    assert one.get(("job", 1), compute(99)) is first and calls == [1]
    assert one.get(("job", 2), compute(2)) == [2] and calls == [1, 2]
    assert ("job", 1) in one and ("job", 1) not in two and len(one) == 2
    assert two.get(("job", 1), compute(3)) == [3] and calls == [1, 2, 3]
    assert one.get(("job", 1), compute(4)) == [1]


def check_something(memo: Memo):
    """A check that computes what another step needs."""
    value = memo.get(("something",), lambda: 0.5)
    return claim("something", "a value", value, "≤", 1.0, "a claim")


def test_a_check_bound_to_a_memo_keeps_its_name_module_and_docstring():
    memo = Memo()
    bound = with_memo(check_something, memo)
    assert (bound.__name__, bound.__module__, bound.__doc__) == (
        "check_something", __name__, check_something.__doc__)
    assert bound().passed and ("something",) in memo


@pytest.fixture(scope="module")
def phantom():
    return itogen.load("phantom_omni")


def test_a_record_from_a_master_computed_once_is_the_same_record(phantom):
    sc = load_scenario("ch6", kind="ch6")
    master = master_motion(phantom, sc, 500)
    alone = simulate_record(phantom, sc, samples=500, seed=3)
    given = simulate_record(phantom, sc, samples=500, seed=3, master=master)
    for name in ("t", "qm", "qs", "tau"):
        assert np.array_equal(getattr(alone, name), getattr(given, name)), name
    given.qm[0, 0] = 99.0                      # a record's arrays are its own
    assert master.qm[0, 0] != 99.0
    with pytest.raises(ValueError, match="a master of 500 samples for a record of 400"):
        simulate_record(phantom, sc, samples=400, seed=3, master=master)
