"""Where a model's generated folder is: the package's ``generated/<name>``, a URDF's model that an
earlier command built in the cache (by its robot's name, or its packaged file's), or a folder
path as given; and the fingerprint of the generator whose folders the cache keeps."""

from __future__ import annotations

import hashlib
import importlib.resources
import json
import os
from pathlib import Path

from itogen.runtime.core.compile import LoadError, cache_dir

MANIFEST = "manifest.json"
#: The manifest format this runtime reads (symbolic.codegen.writer.MANIFEST_FORMAT writes it).
MANIFEST_FORMAT = 4


def generator_fingerprint() -> str:
    """``f3-1a2b3c4d``: the manifest format and a hash of the generator's sources (symbolic/),
    so that a URDF's cached code is made again when the code that generates it changes
    (about 2 ms: read on each use, no memo)."""
    from itogen import symbolic

    h = hashlib.sha256()
    for source in sorted(Path(symbolic.__file__).parent.rglob("*.py")):
        h.update(source.read_bytes())
    return f"f{MANIFEST_FORMAT}-{h.hexdigest()[:8]}"


def generated_root() -> Path:
    """The ``generated/`` folder shipped with the package."""
    return Path(str(importlib.resources.files("itogen.generated")))


def resolve_folder(name_or_dir: str | os.PathLike) -> Path:
    """The folder of a model: for a bare name ``generated/<name>`` of the package, else a
    URDF's model of that name that an earlier command built in the cache
    (:func:`cached_urdf_model`: the robot's name in the URDF, ``"panda"``, or a packaged
    robot's, ``"panda_arm"``); anything else is the folder path as given."""
    text = str(name_or_dir)
    bare = os.sep not in text and "/" not in text
    candidate = generated_root() / text
    if bare and (candidate / MANIFEST).is_file():
        return candidate
    path = Path(name_or_dir)
    if path.is_dir():
        return path
    if bare:
        cached = cached_urdf_model(text)
        if cached is not None:
            return cached
    known = sorted(p.name for p in generated_root().iterdir() if (p / MANIFEST).is_file())
    built = sorted({p.parent.name for p in _urdf_manifests("*")})
    raise LoadError(f"no generated model {text!r}: the package has {', '.join(known)}"
                    + (f", the cache has {', '.join(built)} (URDF models built earlier)"
                       if built else "")
                    + "; a URDF's model loads by its name once a command has built it (e.g. "
                    "`itogen simulate --urdf FILE`), or give a folder written by "
                    "`itogen generate`")


def _urdf_manifests(name: str, key: str = "*") -> list[Path]:
    """The manifests of the URDF models named ``name`` in the cache, of the URDF whose cache
    key is ``key`` (any), that this generator wrote."""
    return sorted((cache_dir() / "urdf" / generator_fingerprint()).glob(
        f"{key}/{name}/{MANIFEST}"))


def cached_urdf_model(name: str) -> Path | None:
    """The cache folder of the URDF model ``name`` that ``simulate --urdf`` and the other
    commands built, or None. Of several, the one made without options (no locked joints,
    no repaired inertia, no Chapter 5 group) and then the newest; two different URDFs of the
    same robot name are ambiguous and refused, naming their folders."""
    from itogen.runtime.robots import robot_names, robot_path

    manifests = _urdf_manifests(name)
    if not manifests and name in robot_names():      # a packaged robot's file name
        key = hashlib.sha256(robot_path(name).read_bytes()).hexdigest()[:16]
        manifests = _urdf_manifests("*", f"{key}*")
    found = [m.parent for m in manifests
             if json.loads(m.read_text()).get("format") == MANIFEST_FORMAT]
    if not found:
        return None
    plain = [f for f in found if "-" not in f.parent.name] or found
    urdfs = sorted({f.parent.name.split("-")[0] for f in plain})
    if len(urdfs) > 1:
        raise LoadError(f"model {name!r} was built from {len(urdfs)} different URDFs in the "
                        f"cache; load one by its folder: "
                        + ", ".join(str(max((f for f in plain if f.parent.name.startswith(u)),
                                            key=_mtime)) for u in urdfs))
    return max(plain, key=_mtime)


def _mtime(folder: Path) -> float:
    return (folder / MANIFEST).stat().st_mtime
