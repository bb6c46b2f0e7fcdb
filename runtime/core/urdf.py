"""Generated code for a URDF, made on first use and kept in the cache (``--urdf PATH``).

``itogen simulate --urdf panda.urdf`` needs the robot's generated functions; they are
generated once into ``<cache>/urdf/<fingerprint>/<sha256[:16]>/<robot>/`` (the same cache as
the compiled libraries, :func:`runtime.core.compile.cache_dir`; the fingerprint names the
generator that wrote them, :func:`generator_fingerprint`) and reused while the file's content
is the same. A model made with locked joints or repaired inertias has a folder of its own,
``<sha256[:16]>-<options' sha256[:12]>``. ``itogen generate --urdf PATH --out DIR`` writes them
where you choose instead.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Mapping
from pathlib import Path

from itogen.runtime.core.compile import cache_dir as _cache_root  # cache_dir= is a keyword
from itogen.runtime.core.compile import file_lock
from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.folders import MANIFEST, generator_fingerprint
from itogen.runtime.core.progress import Progress


def check_urdf_path(path: Path) -> None:
    """One line that says what is wrong with ``--urdf PATH``, if anything."""
    if not path.exists():
        raise ItogenError(f"URDF file {str(path)!r} does not exist")
    if not path.is_file():
        what = "a folder" if path.is_dir() else "not a regular file (a device or pipe)"
        raise ItogenError.naming(f"{path}: {what}; {{urdf}} takes a robot's .urdf file")
    if path.suffix.lower() != ".urdf":
        raise ItogenError.naming(f"{path}: not a .urdf file; {{urdf}} takes a robot's URDF (XML)")


def cache_key(data: bytes, *, lock: Mapping[str, float | None] | None = None,
              fix_inertia: bool = False, sensitivity: bool = False) -> str:
    """The cache folder's name of a URDF's model: its bytes' sha256, and when the model is
    made or generated with options, theirs."""
    key = hashlib.sha256(data).hexdigest()[:16]
    if not lock and not fix_inertia and not sensitivity:
        return key
    chosen = {"lock": dict(sorted((lock or {}).items())), "fix_inertia": fix_inertia}
    if sensitivity:             # absent otherwise: the folders made before it keep their names
        chosen["sensitivity"] = True
    options = json.dumps(chosen, sort_keys=True)
    return f"{key}-{hashlib.sha256(options.encode()).hexdigest()[:12]}"


def generated_for_urdf(path, *, lock: Mapping[str, float | None] | None = None,
                       fix_inertia: bool = False, quiet: bool = False,
                       sensitivity: bool = False,
                       cache_dir: str | os.PathLike | None = None) -> Path:
    """The generated folder of a URDF's model (``lock``, ``fix_inertia``: as
    :func:`~symbolic.dynamics.models.from_urdf` takes them), generated now if the cache
    (``cache_dir``, default :func:`runtime.core.compile.cache_dir`) has none.
    ``sensitivity``: a folder that also holds the Chapter 5 group, its linearisation chained
    through the blocks' Jacobians (``GenerateOptions.linearisation``)."""
    path = Path(path)
    check_urdf_path(path)
    root = _cache_root(cache_dir) / "urdf" / generator_fingerprint() / cache_key(
        path.read_bytes(), lock=lock, fix_inertia=fix_inertia, sensitivity=sensitivity)
    root.parent.mkdir(parents=True, exist_ok=True)
    # Looked for and generated under one lock across processes: two commands (or two test
    # workers) that want the same model generate it once, and none reads a half-written one.
    with file_lock(root.parent / f"{root.name}.lock"):
        existing = [p for p in root.glob(f"*/{MANIFEST}")] if root.is_dir() else []
        if existing:
            return existing[0].parent
        return _generate(path, root, lock=lock, fix_inertia=fix_inertia, quiet=quiet,
                         sensitivity=sensitivity)


def _generate(path: Path, root: Path, *, lock, fix_inertia, quiet, sensitivity) -> Path:
    """Generate the URDF's model into ``root`` (:func:`generated_for_urdf`'s, its lock held)."""
    from itogen.symbolic.codegen.workspace import GenerateOptions, Workspace
    from itogen.symbolic.codegen.writer import generate_model  # the one symbolic import: generating
    from itogen.symbolic.dynamics.models import from_urdf

    model = from_urdf(path, lock=lock, fix_inertia=fix_inertia)
    options = (GenerateOptions(sensitivity=True, linearisation="chained") if sensitivity
               else GenerateOptions())
    if not quiet:
        joints = f"{model.n} joint" + ("s" if model.n != 1 else "")
        print(f"itogen: generating code for {model.name} ({joints}) from {path.name}, "
              f"once, into {root}", file=sys.stderr)
        for note in model.manifest_extra.get("notes", []):
            print(f"itogen: note: {note}", file=sys.stderr)
    with Progress(1, f"generating {model.name}", enabled=not quiet, min_seconds=1.0) as bar:
        return generate_model(Workspace(model, options), root, steps=bar)


def urdf_joint_names(path, *, lock: Mapping[str, float | None] | None = None,
                     fix_inertia: bool = False) -> list[str]:
    """The joints of a URDF's model, in q's order, before its code is generated: from its
    cached manifest when there is one, else from the model itself (seconds, where generating
    takes minutes), so that a record can be checked against them first."""
    path = Path(path)
    check_urdf_path(path)
    root = _cache_root() / "urdf" / generator_fingerprint() / cache_key(
        path.read_bytes(), lock=lock, fix_inertia=fix_inertia)
    for manifest in sorted(root.glob(f"*/{MANIFEST}")) if root.is_dir() else []:
        return list(json.loads(manifest.read_text())["joint_names"])
    from itogen.symbolic.dynamics.models import from_urdf  # the model only: nothing generated

    return list(from_urdf(path, lock=lock, fix_inertia=fix_inertia).manifest_extra[
        "joint_names"])


def link_kinematics_for(path, link: str, *, lock: Mapping[str, float | None] | None = None,
                        fix_inertia: bool = False,
                        cache_dir: str | os.PathLike | None = None) -> Path:
    """The serialized ``link_kinematics(q) -> (R, p, J)`` of one link of a URDF's model, in
    that model's cache folder, made now if it is not there (a link not in the robot is
    refused naming its links; ``cache_dir``: as :func:`generated_for_urdf` takes it)."""
    # generating, as above
    from itogen.symbolic.dynamics.models.link_kinematics import link_kinematics_function

    return _link_function(path, link, "link", link_kinematics_function, lock=lock,
                          fix_inertia=fix_inertia, cache_dir=cache_dir)


def contact_plant_for(path, link: str, *, lock: Mapping[str, float | None] | None = None,
                      fix_inertia: bool = False,
                      cache_dir: str | os.PathLike | None = None) -> Path:
    """The serialized ``contact_plant_step`` of a URDF's model with ``link`` touching a
    surface (:func:`symbolic.force.contact_plant.contact_plant_function`), cached as
    :func:`link_kinematics_for` is."""
    from itogen.symbolic.codegen.workspace import Workspace  # generating, as above
    from itogen.symbolic.force.contact_plant import contact_plant_function

    def build(model, link):
        return contact_plant_function(Workspace(model), link)

    return _link_function(path, link, "contact", build, lock=lock, fix_inertia=fix_inertia,
                          cache_dir=cache_dir)


def _link_function(path, link: str, kind: str, build, *, lock, fix_inertia,
                   cache_dir) -> Path:
    """``<model folder>/<kind>_<sha256(link)[:12]>.casadi``: ``build(model, link)`` saved
    there once (written aside and renamed, so that a reader never sees half a file)."""
    folder = generated_for_urdf(path, lock=lock, fix_inertia=fix_inertia, cache_dir=cache_dir)
    digest = hashlib.sha256(link.encode()).hexdigest()[:12]
    target = folder / f"{kind}_{digest}.casadi"
    if not target.is_file():
        from itogen.symbolic.dynamics.models import from_urdf

        fn = build(from_urdf(path, lock=lock, fix_inertia=fix_inertia), link)
        tmp = target.with_suffix(f".{os.getpid()}.tmp")
        fn.save(str(tmp))
        os.replace(tmp, target)
    return target


def contact_link_library(path, link: str, *, lock: Mapping[str, float | None] | None = None,
                         fix_inertia: bool = False,
                         cache_dir: str | os.PathLike | None = None) -> Path:
    """The compiled ``force_link_step`` and ``force_link_nll`` of a URDF's model whose unknown
    is the force at a point of ``link`` (:func:`symbolic.force.contact_link.
    contact_link_functions`): their C generated into the model's cache folder once, compiled
    into the cache by content. A link not in the robot is refused in one line naming its
    links."""
    from itogen.runtime.core.compile import compile_helper

    folder = generated_for_urdf(path, lock=lock, fix_inertia=fix_inertia, cache_dir=cache_dir)
    source = folder / f"forcelink_{hashlib.sha256(link.encode()).hexdigest()[:12]}.c"
    if not source.is_file():
        import casadi as ca

        from itogen.symbolic.codegen.workspace import Workspace  # generating, as above
        from itogen.symbolic.dynamics.lagrangian import ModelError
        from itogen.symbolic.dynamics.models import from_urdf
        from itogen.symbolic.force.contact_link import contact_link_functions

        model = from_urdf(path, lock=lock, fix_inertia=fix_inertia)
        try:
            functions = contact_link_functions(Workspace(model), link)
        except ModelError as exc:
            raise ItogenError.naming(f"{{contact_link}}: {exc}") from None
        gen = ca.CodeGenerator(f"{source.stem}.c")
        for fn in functions:
            gen.add(fn)
        tmp = folder / f".{source.stem}.{os.getpid()}"
        tmp.mkdir(exist_ok=True)
        gen.generate(f"{tmp}/")
        os.replace(tmp / source.name, source)
        tmp.rmdir()
    return compile_helper(source, cache_dir=cache_dir)
