"""The stochastic loop on the fixture zoo's public robots, not only their equations: the default
``itogen simulate --urdf ROBOT --law fixed`` (tests/fixtures/urdf/README.md lists the robots)
stays finite, tracks every joint within 10 mrad RMS and saturates in at most 1 % of the samples.

Four small robots run in the default suite; the arms of 6 joints and more (generated and
compiled cold, up to minutes each) are marked slow.
"""

from __future__ import annotations

import pytest

from itogen.runtime.control.simulate import simulate
from itogen.runtime.core.loader import read_manifest
from itogen.runtime.core.scenario import default_scenario
from itogen.runtime.core.urdf import generated_for_urdf
from tests.helpers import robot_urdf

FAST = ("double_pendulum", "asr_twodof", "finger_edu", "mimic_chain")
SLOW = ("chain_prismatic", "so100", "kinova", "z1", "ur5_robot", "panda_arm", "xarm7", "panda",
        "xarm7_gripper", "solo", "allegro_right_hand", "baxter_arms", "baxter")
#: The options a robot needs to load (``--fix-inertia``).
OPTIONS = {"allegro_right_hand": {"fix_inertia": True}}
#: The bounds of the issue this loop answers: RMS per joint [rad], share of saturated samples.
MAX_RMS, MAX_SATURATED = 10e-3, 0.01


@pytest.mark.parametrize("name", [*FAST, *(pytest.param(n, marks=pytest.mark.slow)
                                           for n in SLOW)])
def test_default_loop_tracks_every_joint(name):
    folder = generated_for_urdf(robot_urdf(name), quiet=True, **OPTIONS.get(name, {}))
    sc = default_scenario(read_manifest(folder), str(folder))
    s = simulate(sc, "fixed", seeds=2, model=str(folder), executor="serial", progress=False)
    assert s["diverged"] == 0, s["diverged_runs"]
    rms = s["rms_position"]["mean"]
    assert all(r is not None for r in rms)
    assert max(rms) <= MAX_RMS, dict(zip(read_manifest(folder)["joint_names"], rms))
    assert s["saturated_samples"] <= MAX_SATURATED * s["seeds"] * sc.n_samples
