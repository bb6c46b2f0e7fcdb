"""The estimation tests' model, its in-memory Functions and the Chapter 6 record they share."""

from __future__ import annotations

import numpy as np
import pytest

import itogen
from itogen.runtime.core.records import simulate_record
from itogen.runtime.core.scenario import load_scenario
from itogen.symbolic.estimation import master_slave as ms


def ch6(**changes):
    """The ch6 scenario with ``changes`` to its data."""
    sc = load_scenario("ch6", kind="ch6")
    sc.data.update(changes)
    return sc


def truth_kappa(record):
    """κ = [vec Kp; vec Kd] of a simulated record's truth."""
    return np.concatenate([record.truth["Kp"].ravel(order="F"),
                           record.truth["Kd"].ravel(order="F")])


@pytest.fixture(scope="module")
def gen():
    return itogen.load("phantom_omni")


@pytest.fixture(scope="module")
def ref(workspaces):
    """In-memory (symbolic) Functions, built as ``codegen`` builds the generated ones, for the
    functions used here (``committed_functions`` builds all of every model: ~20 s each)."""
    ws = workspaces["phantom_omni"]
    entries = ms.generated(ws)["estimation"]
    fns = {e.fn.name(): e.fn for e in entries}
    fns.update({k: ws.function(k) for k in ("M", "N", "psi_jac")})
    return fns


@pytest.fixture(scope="module")
def record(gen):
    """ch6 as shipped: thesis gains, σ_E = 1e-4, 20 s, seed 0."""
    return simulate_record(gen, ch6(), seed=0)
