"""The Chapter 6 Monte Carlo is shared through the run's memo: a report section takes the
records its check estimated, another memo (or a checkpoint) estimates them anew."""

from __future__ import annotations

import numpy as np

import itogen.runtime.core.campaign as campaign
from itogen.runtime.core.memo import Memo
from itogen.runtime.estimation import accuracy
from itogen.runtime.estimation.accuracy import monte_carlo
from itogen.runtime.estimation.checks import estimation_checks
from tests.estimation.conftest import ch6


def _counted(monkeypatch) -> list:
    calls = []
    real = campaign.run_campaign

    def run_campaign(task, items, **options):
        calls.append(len(items))
        return real(task, items, **options)

    monkeypatch.setattr(accuracy, "run_campaign", run_campaign)
    return calls


def test_one_memo_runs_the_records_once(gen, monkeypatch, tmp_path):
    calls = _counted(monkeypatch)
    memo, sc = Memo(), ch6()
    options = {"trials": 3, "samples": 400, "executor": "serial", "progress": False}
    first = monte_carlo(gen, sc, **options, memo=memo)
    assert monte_carlo(gen, sc, **options, memo=memo) is first and calls == [3]
    again = monte_carlo(gen, sc, **options, memo=Memo())
    alone = monte_carlo(gen, sc, **options)
    monte_carlo(gen, sc, **options, memo=memo, checkpoint=tmp_path / "c")
    assert calls == [3, 3, 3, 3]
    for other in (again, alone):
        assert np.array_equal(other["kappa"], first["kappa"])


def test_the_efficiency_check_keeps_its_records_in_the_memo_it_is_given(monkeypatch):
    asked = []

    def monte_carlo(gen, sc, *, trials, samples, memo):
        asked.append(memo)
        return {"var_over_crlb": np.ones(8), "bias_over_crlb_std": np.zeros(8),
                "var_ratio_std": 0.07}

    monkeypatch.setattr(accuracy, "monte_carlo", monte_carlo)
    memo = Memo()
    check = estimation_checks(memo=memo)[-1]
    assert check.__name__ == "check_monte_carlo" and check().passed
    assert asked == [memo]
    assert [c.__name__ for c in estimation_checks(quick=True, memo=memo)] == [
        c.__name__ for c in estimation_checks()[:-1]]
