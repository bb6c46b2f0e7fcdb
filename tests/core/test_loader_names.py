"""A model loads by its name: the package's, or a URDF's that a command built in the cache (a
new user ran ``itogen simulate --urdf lbr_iiwa.urdf``, then ``itogen.load("lbr_iiwa")`` failed
with a message that did not say how to load it)."""

from __future__ import annotations

import shutil

import pytest

import itogen
from itogen.runtime.core.urdf import generated_for_urdf
from tests.helpers import robot_urdf


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ITOGEN_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_a_urdf_model_built_once_loads_by_its_name(cache):
    folder = generated_for_urdf(robot_urdf("double_pendulum"), quiet=True)
    gen = itogen.load("2dof_planar", groups=())
    assert gen.folder == folder and gen.name == "2dof_planar"
    with_options = generated_for_urdf(robot_urdf("double_pendulum"), quiet=True,
                                      sensitivity=True)
    assert with_options != folder
    assert itogen.load("2dof_planar", groups=()).folder == folder   # the one without options


def test_an_unknown_name_says_what_there_is_and_how_to_load_it(cache):
    generated_for_urdf(robot_urdf("double_pendulum"), quiet=True)
    with pytest.raises(itogen.LoadError) as refused:
        itogen.load("lbr_iiwa")
    message = str(refused.value)
    assert "the package has phantom_omni, planar_arm_2" in message
    assert "the cache has 2dof_planar" in message and "itogen simulate --urdf FILE" in message


def test_two_urdfs_of_one_robot_name_are_refused_naming_their_folders(cache):
    folder = generated_for_urdf(robot_urdf("double_pendulum"), quiet=True)
    other = folder.parent.parent / ("0" * 16) / folder.name       # another URDF's sha, same name
    shutil.copytree(folder, other)
    with pytest.raises(itogen.LoadError, match="built from 2 different URDFs") as refused:
        itogen.load("2dof_planar")
    assert str(folder) in str(refused.value) and str(other) in str(refused.value)


def test_a_packaged_robot_loads_by_its_file_name_too(cache):
    """``--urdf double_pendulum`` builds the model its URDF names ``2dof_planar``: a user then
    tries ``itogen.load("double_pendulum")``."""
    folder = generated_for_urdf(robot_urdf("double_pendulum"), quiet=True)
    assert itogen.load("double_pendulum", groups=()).folder == folder


def test_a_folder_another_generator_wrote_is_not_loaded_by_name(cache):
    """The cache keeps each generator's folders apart (its fingerprint); one written by an
    older itogen may lack functions this one calls, so a name does not find it."""
    folder = generated_for_urdf(robot_urdf("double_pendulum"), quiet=True)
    older = cache / "urdf" / "f4-00000000" / folder.parent.name
    shutil.move(folder.parent, older)
    with pytest.raises(itogen.LoadError, match="no generated model '2dof_planar'"):
        itogen.load("2dof_planar")
