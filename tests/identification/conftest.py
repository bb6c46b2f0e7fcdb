"""The double pendulum's identification case, shared by the modules that read it."""

from __future__ import annotations

import pytest

from tests.helpers import robot_urdf


@pytest.fixture(scope="session")
def case(tmp_path_factory):
    """A CAD guess of the packaged double pendulum and two 6 s closed-loop records of the true
    arm (:func:`~runtime.identification.simulate.identification_case`)."""
    from itogen.runtime.identification.simulate import identification_case

    return identification_case(robot_urdf("double_pendulum"), tmp_path_factory.mktemp("identify"),
                               seconds=6.0)
