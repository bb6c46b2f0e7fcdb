"""The robots that ship with itogen: plain URDF files (README.md here gives each one's source,
licence and changes), found with :mod:`importlib.resources` so that an installed copy has them.

:func:`resolve_urdf` reads a ``--urdf`` argument as a file or as one of these names
(``ur5_robot``), so that a packaged robot is found from any working directory.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from itogen.runtime.core.errors import ItogenError

SUFFIX = ".urdf"


def _folder() -> Path:
    """This package's folder on disk (the URDFs are files there, in a checkout or installed:
    setuptools installs itogen unzipped, so the resource is a real path that a subprocess, a
    cache key and Pinocchio can read)."""
    return Path(str(resources.files(__name__)))


def robot_names() -> tuple[str, ...]:
    """The packaged robots' names, sorted: each file's stem (``"ur5_robot"``)."""
    return tuple(sorted(p.name.removesuffix(SUFFIX) for p in _folder().iterdir()
                        if p.name.endswith(SUFFIX)))


def robot_path(name: str) -> Path:
    """The packaged URDF of the robot ``name`` (with or without ``.urdf``); a name that is not
    packaged is refused in one line naming the ones that are."""
    stem = name.removesuffix(SUFFIX)
    if stem not in robot_names():
        raise ItogenError(f"no packaged robot {name!r}; itogen ships {_listed()}")
    return _folder() / f"{stem}{SUFFIX}"


def resolve_urdf(text: str | Path) -> Path:
    """The URDF file that ``--urdf TEXT`` means: an existing file is itself; otherwise a
    packaged robot's name (``"ur5_robot"`` or ``"ur5_robot.urdf"``) is its packaged file.

    Anything else that exists (a folder, a device) is returned for
    :func:`~runtime.core.urdf.check_urdf_path` to say what is wrong with it; a path that does not
    exist and names no packaged robot is refused in one line naming the packaged robots.

    Raises
    ------
    ItogenError
        ``text`` is neither an existing path nor a packaged robot's name.
    """
    path = Path(text).expanduser()
    if path.is_file():
        return path
    if str(text).removesuffix(SUFFIX) in robot_names():
        return robot_path(str(text))
    if str(text) and path.exists():       # Path("") is the working directory: not meant
        return path
    raise ItogenError(f"URDF file {str(text)!r} does not exist, and no robot that ships with "
                      f"itogen has that name ({_listed()})")


def _listed() -> str:
    return ", ".join(robot_names())
