"""Where a model's generated folder is: the package's ``generated/<name>``, a URDF's model that an
earlier command built in the cache, or a folder path as given."""

from __future__ import annotations

import importlib.resources
import json
import os
from pathlib import Path

from itogen.runtime.core.compile import LoadError, cache_dir

MANIFEST = "manifest.json"
#: The manifest format this runtime reads (symbolic.codegen.writer.MANIFEST_FORMAT writes it).
MANIFEST_FORMAT = 4


def generated_root() -> Path:
    """The ``generated/`` folder shipped with the package."""
    return Path(str(importlib.resources.files("itogen.generated")))


def resolve_folder(name_or_dir: str | os.PathLike) -> Path:
    """The folder of a model: for a bare name ``generated/<name>`` of the package, else a
    URDF's model of that name that an earlier command built in the cache
    (:func:`cached_urdf_model`); anything else is the folder path as given."""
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


def _urdf_manifests(name: str) -> list[Path]:
    """The manifests of the URDF models named ``name`` in the cache (every generator's)."""
    return sorted((cache_dir() / "urdf").glob(f"*/*/{name}/{MANIFEST}"))


def cached_urdf_model(name: str) -> Path | None:
    """The cache folder of the URDF model ``name`` that ``simulate --urdf`` and the other
    commands built, or None. Of several, the one made without options (no locked joints,
    no repaired inertia, no Chapter 5 group) and then the newest; two different URDFs of the
    same robot name are ambiguous and refused, naming their folders."""
    found = [m.parent for m in _urdf_manifests(name)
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
