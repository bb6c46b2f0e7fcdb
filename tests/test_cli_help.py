"""What ``itogen --help`` and the subcommands' helps tell a new user: that a URDF is the usual
way in, and which of estimate and force takes which record."""

from __future__ import annotations

from tests.helpers import run_itogen


def test_estimate_and_force_say_which_is_which(tmp_path):
    """A new user read estimate's summary ("PD gains and the environment force") and gave it
    one arm's record: each command's help now says what it takes and points to the other."""
    top = " ".join(run_itogen("--help", cwd=tmp_path).stdout.split())
    assert "estimate a slave robot's PD gains and the random force it meets, from a " \
           "master–slave record" in top
    assert "force an arm's external joint torque" in top
    estimate = run_itogen("estimate", "--help", cwd=tmp_path).stdout
    force = run_itogen("force", "--help", cwd=tmp_path).stdout
    assert "itogen force" in " ".join(estimate.split())
    assert "itogen estimate" in " ".join(force.split())


def test_help_says_a_urdf_is_the_usual_way_in(tmp_path):
    text = " ".join(run_itogen("--help", cwd=tmp_path).stdout.split())
    assert "The usual way in is your robot's URDF: `itogen simulate --urdf my_arm.urdf`" in text
