"""The packaged robots: found through importlib.resources, and a robot's name accepted where a
URDF path is (:func:`runtime.robots.resolve_urdf`)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import pytest

from itogen.runtime.core.errors import ItogenError
from itogen.runtime.robots import resolve_urdf, robot_names, robot_path

PACKAGED = ("double_pendulum", "panda_arm", "ur5_robot")


def test_the_packaged_robots_are_the_package_datas_urdfs():
    folder = Path(str(resources.files("itogen.runtime.robots")))
    assert robot_names() == PACKAGED
    assert sorted(p.stem for p in folder.glob("*.urdf")) == list(PACKAGED)
    for name in PACKAGED:
        assert robot_path(name) == robot_path(f"{name}.urdf") == folder / f"{name}.urdf"
        assert robot_path(name).is_file()


def test_an_unknown_robot_is_refused_naming_the_packaged_ones():
    with pytest.raises(ItogenError) as info:
        robot_path("ur10")
    message = str(info.value)
    assert "'ur10'" in message and ", ".join(PACKAGED) in message and "\n" not in message


def test_a_packaged_robots_name_resolves_to_its_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)                   # no file of that name here
    assert resolve_urdf("ur5_robot") == robot_path("ur5_robot")
    assert resolve_urdf("panda_arm.urdf") == robot_path("panda_arm")


def test_an_existing_file_is_itself_even_with_a_robots_name(tmp_path, monkeypatch):
    """A user's own ur5_robot.urdf in the working directory is the one they mean."""
    monkeypatch.chdir(tmp_path)
    Path("ur5_robot.urdf").write_text("<robot/>")
    assert resolve_urdf("ur5_robot.urdf") == Path("ur5_robot.urdf")
    assert resolve_urdf("ur5_robot") == robot_path("ur5_robot")       # no such file: packaged
    own = tmp_path / "arm.urdf"
    own.write_text("<robot/>")
    assert resolve_urdf(str(own)) == own and resolve_urdf(own) == own


def test_an_existing_folder_is_left_for_the_path_check(tmp_path, monkeypatch):
    """``check_urdf_path`` says what is wrong with a folder; the resolver does not hide it."""
    from itogen.runtime.core.urdf import check_urdf_path

    monkeypatch.chdir(tmp_path)
    Path("panda_arm").mkdir()
    assert resolve_urdf("panda_arm") == robot_path("panda_arm")      # the name wins over a folder
    Path("arms").mkdir()
    assert resolve_urdf("arms") == Path("arms")
    with pytest.raises(ItogenError, match="a folder"):
        check_urdf_path(resolve_urdf("arms"))


@pytest.mark.parametrize("text", ["ur10", "missing/ur5_robot", "missing/ur5_robot.urdf",
                                  "ur5_robot.xml", ""])
def test_neither_a_file_nor_a_packaged_robot_is_refused_in_one_line(text, tmp_path,
                                                                     monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ItogenError) as info:
        resolve_urdf(text)
    message = str(info.value)
    assert message == (f"URDF file {text!r} does not exist, and no robot that ships with "
                       f"itogen has that name ({', '.join(PACKAGED)})")
