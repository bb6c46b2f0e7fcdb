"""Identification on data no line of itogen integrated: MuJoCo's double pendulum (the truth URDF,
viscous friction 0.05) tracking multisines by the CAD guess's computed torque, with torque noise
the command does not show. Maximum likelihood improves on the guess and on both least-squares
fits, with an honest σ; the least-squares fits are biased by the closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from itogen.runtime.force.record import ForceRecord
from itogen.runtime.identification.identify import identify
from itogen.runtime.identification.report import mass_matrix_error
from itogen.runtime.identification.urdf_parameters import theta_of
from tests.helpers import robot_urdf
from tests.identification.mujoco_identification import mujoco_identification_record

pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def fits(tmp_path_factory):
    from itogen.runtime.identification.likelihood import FilterModel
    from itogen.runtime.identification.simulate import identification_case, multisine

    folder = tmp_path_factory.mktemp("mujoco_identify")
    case = identification_case(robot_urdf("double_pendulum"), folder, seconds=1.0)
    truth, cad, gen = case["truth"], case["cad"], case["gen"]
    cad_theta, mass = theta_of(cad, cad.prior)[0], gen.fast("M")
    records = []
    for k in range(2):
        reference = multisine(truth.limits, 6.0, seed=20 + k)
        t, z, tau = mujoco_identification_record(
            (folder / "truth.urdf").read_text(), truth.joints, reference,
            cad.torque(*reference[1:]), lambda q: mass(q, cad_theta), seed=k)
        records.append(ForceRecord(t=t, q=z, tau=tau, dt=1e-3))
    fm = FilterModel.of(gen, cad)
    return case, {m: identify(cad, records[0], records[1], method=m, filter_model=fm)
                  for m in ("wls", "consistent", "ml")}


def test_maximum_likelihood_beats_the_guess_and_least_squares_on_mujoco(fits):
    case, results = fits
    truth, cad = case["truth"], case["cad"]
    error = {m: mass_matrix_error(cad, r.p, truth) for m, r in results.items()}
    assert error["ml"] < mass_matrix_error(cad, cad.prior, truth), error
    assert error["ml"] < min(error["wls"], error["consistent"]), error


def test_only_the_likelihood_sigma_is_honest_on_mujoco(fits):
    case, results = fits
    exact = case["cad"].base.base_of(case["truth"].prior)

    def median_z(r):
        return np.median([abs(b - e) / s for b, e, s in zip(r.base, exact, r.base_sigma,
                                                             strict=True) if s is not None])

    assert median_z(results["ml"]) < 1.5
    assert median_z(results["wls"]) > 3 and median_z(results["consistent"]) > 3
