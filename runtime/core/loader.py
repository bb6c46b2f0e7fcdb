"""Load a generated model folder: verify its manifest, compile its C once, return its Functions.

The C sources are compiled with the system compiler into a cache folder outside the source
tree (``cache_dir=``, else ``ITOGEN_CACHE_DIR``, else the user's cache dir), keyed by the
sources' hash, and loaded with ``casadi.external``. Without a compiler the serialized bundle
``functions.casadi.bz2`` is used, with one warning; ``ITOGEN_REQUIRE_COMPILED=1`` makes that
an error.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

from itogen.runtime.core.compile import LoadError, compile_groups, compile_library, compiler
from itogen.runtime.core.dynamics_api import PUBLIC, Dynamics
from itogen.runtime.core.fastcall import FastFunction, VMFunction
from itogen.runtime.core.folders import MANIFEST, MANIFEST_FORMAT, resolve_folder
from itogen.runtime.core.threads import batch as spread_batch
from itogen.runtime.core.threads import threads_available


class FallbackWarning(UserWarning):
    """No compiled library: the serialized CasADi Functions run in the virtual machine."""


def read_manifest(folder: Path) -> dict:
    """Read and verify ``manifest.json``: its format, the casadi version and the sha256 of
    every file (a few ms a MB: a loaded model holds its manifest, and is verified once)."""
    path = folder / MANIFEST
    if not path.is_file():
        raise LoadError(f"{folder}: no {MANIFEST}; not a folder written by `itogen generate`")
    try:
        manifest = json.loads(path.read_text())
        files, version = manifest["files"], manifest["casadi_version"]
    except (ValueError, KeyError, TypeError) as exc:
        raise LoadError(f"{path}: unreadable manifest ({exc}); run `itogen generate`") from exc
    if manifest.get("format") != MANIFEST_FORMAT:
        raise LoadError(f"{folder}: written by another itogen (manifest format "
                        f"{manifest.get('format')}, this one reads {MANIFEST_FORMAT}); "
                        "run `itogen generate`")
    if version != ca.__version__:
        raise LoadError(f"{folder}: generated with casadi {version} but casadi "
                        f"{ca.__version__} is installed; run `itogen generate` or install "
                        f"casadi=={version}")
    for name, digest in sorted(files.items()):
        file = folder / name
        if not file.is_file():
            raise LoadError(f"{folder}: {name} is missing; run `itogen generate`")
        if hashlib.sha256(file.read_bytes()).hexdigest() != digest:
            raise LoadError(f"{folder}: {name} does not match its sha256 in {MANIFEST} "
                            "(corrupted or edited by hand); run `itogen generate`")
    return manifest


class GeneratedModel(Dynamics):
    """A generated model's Functions as attributes (each θ last) plus ``theta_nominal``, and
    its dynamics by the names a user looks for (:class:`~.dynamics_api.Dynamics`:
    ``mass_matrix``, ``bias_forces``, ``gravity``, ``forward_dynamics``,
    ``inverse_dynamics``)."""

    def __init__(self, folder: Path, manifest: dict, functions: dict, library: Path | None,
                 *, compiled: bool | None = None):
        self.folder = folder
        self.manifest = manifest
        self.name = manifest["model"]
        self.n = int(manifest["n"])
        self.theta_names = tuple(manifest["theta_names"])
        self.theta_nominal = np.array(manifest["theta_nominal"], dtype=float)
        self.theta_halfwidth = np.array(manifest["theta_halfwidth"], dtype=float)
        self.library = library            # one of its compiled libraries (None: the VM)
        self._compiled = library is not None if compiled is None else compiled
        self._functions = functions
        self._fast: dict = {}
        self._spares: dict = {}           # function → more fast callables, for batch's threads
        self._lazy: dict = {}             # function → group compiled on first use
        self._libraries: dict = {}        # function → the library it was loaded from
        self._require = False
        self._cache_dir = None            # where lazy groups compile (None: compile.cache_dir)

    @property
    def compiled(self) -> bool:
        """True when the Functions run compiled C, False when they run the CasADi VM."""
        return self._compiled

    def fast(self, name: str, *, fresh: bool = False):
        """``name`` as a numpy-in, numpy-out callable: the compiled C through ctypes (no DM
        conversion), or the CasADi VM without a compiler. Not thread-safe: one per thread
        (``fresh``: a new one, with its own buffers, for another thread)."""
        if fresh or name not in self._fast:
            if name not in self.manifest["functions"]:
                raise AttributeError(self._unknown(name))
            fn = getattr(self, name)
            compiled = self.manifest["functions"][name].get("compiled", True)
            library = self.library_for(name) if compiled else None
            made = FastFunction(library, fn, name=name) if library else VMFunction(fn)
            if fresh:
                return made
            self._fast[name] = made
        return self._fast[name]

    def batch(self, name: str, *args, threads: int | None = None) -> list[np.ndarray]:
        """``name`` over N states (as ``fast(name).batch`` takes them, inputs by position) on
        ``threads`` threads (default: every core this process may use, at most
        :data:`~runtime.core.threads.THREADS`): the compiled C's loop over runs of the states,
        the GIL released. The same numbers as one thread's, in the same order."""
        count = threads_available() if threads is None else int(threads)
        if count < 1:
            raise ValueError(f"threads={threads}: give 1 or more")
        spares = self._spares.setdefault(name, [])
        while len(spares) < count - 1:
            spares.append(self.fast(name, fresh=True))
        return spread_batch([self.fast(name), *spares[:count - 1]], args)

    def _load_lazy(self, name: str) -> ca.Function:
        """Compile the function's group now (once, cached on disk) and load it."""
        group = self._lazy[name]
        try:
            if not self._compiled:
                raise LoadError("no compiled library")
            library = compile_library(self.folder, self.manifest, [group],
                                      cache_dir=self._cache_dir)
            fn = ca.external(self.symbol(name), str(library))
            self._libraries[name] = library
        except LoadError as exc:
            if self._compiled:
                _fallback_warning(exc, self._require)
            fn = load_serialized(self.folder, name, self.manifest, bundle=self.bundle())
        self._functions[name] = fn
        return fn

    def symbol(self, name: str) -> str:
        """The C symbol of function ``name`` (``itogen_<model>_<name>``)."""
        return symbol(self.manifest, name)

    def serialized(self, name: str) -> ca.Function:
        """``name`` from the serialized bundle, run in CasADi's VM: for a function called once,
        where compiling its group would cost more than the call saves."""
        return load_serialized(self.folder, name, self.manifest, bundle=self.bundle())

    def bundle(self) -> dict[str, ca.Function]:
        """The serialized bundle's Functions by name, read on first use and kept."""
        if self.__dict__.get("_bundle") is None:
            self._bundle = serialized_functions(self.folder, self.manifest)
        return self._bundle

    def library_for(self, name: str) -> Path | None:
        """The shared library a function runs from (None when it runs in the CasADi VM)."""
        fn = getattr(self, name)
        if not fn.is_a("External"):
            return None
        return self._libraries.get(name, self.library)

    @property
    def function_names(self) -> list[str]:
        return sorted({*self._functions, *self.__dict__.get("_lazy", {})})

    def __getattr__(self, name: str) -> ca.Function:
        functions = self.__dict__.get("_functions", {})
        if name in functions:
            return functions[name]
        if name in self.__dict__.get("_lazy", {}):
            return self._load_lazy(name)
        raise AttributeError(self._unknown(name))

    def _unknown(self, name: str) -> str:
        """What a name that is no generated function is, or which names there are."""
        model = self.__dict__.get("name")
        if name in PUBLIC:
            return (f"{name!r} of model {model!r} is a method, gen.{name}(…), built on the "
                    f"generated {PUBLIC[name]}; fast() takes a generated function's name")
        return (f"generated model {model!r} has no function {name!r}; its dynamics by name: "
                f"{', '.join(PUBLIC)}; its generated functions: "
                f"{', '.join(sorted(self.__dict__.get('manifest', {}).get('functions', {})))}")

    def __dir__(self):
        return [*super().__dir__(), *self._functions]

    def __repr__(self):
        kind = "compiled" if self.compiled else "casadi VM"
        return f"<GeneratedModel {self.name} ({kind}): {', '.join(self.function_names)}>"


def symbol(manifest: dict, name: str) -> str:
    """The C symbol of a generated function: the manifest's ``symbol_prefix`` and its name."""
    return manifest["symbol_prefix"] + name


def unpack_stream(data: bytes) -> str:
    """The bundle's bytes (bzip2 of the serialized stream) → CasADi's text stream."""
    import bz2

    raw = np.frombuffer(bz2.decompress(data), dtype=np.uint8)
    letters = np.empty(2 * raw.size, dtype=np.uint8)
    letters[0::2], letters[1::2] = raw >> 4, raw & 15
    return (letters + ord("a")).tobytes().decode("ascii")


def serialized_functions(folder: Path, manifest: dict) -> dict[str, ca.Function]:
    """The Functions of the folder's serialized bundle by name (a :class:`GeneratedModel`
    reads its bundle once and keeps it)."""
    info = manifest.get("serialized")
    if info is None:
        raise LoadError(f"{folder}: manifest has no serialized bundle (written by an older "
                        "itogen); run `itogen generate`")
    fns = ca.StringDeserializer(unpack_stream((folder / info["file"]).read_bytes())).unpack()
    return dict(zip(info["functions"], fns))


def load_serialized(folder: Path, name: str, manifest: dict, *,
                    bundle: dict[str, ca.Function] | None = None) -> ca.Function:
    """A Function from the serialized bundle (``bundle``: the bundle already read, else it is
    read now); a ``mapaccum`` or ``map`` of a per-sample Function is rebuilt from that
    Function as the manifest says."""
    fallback = manifest["functions"][name].get("fallback")
    if fallback is not None and fallback["kind"] == "none":
        raise LoadError(f"{name} is only available compiled (its serialized form would be "
                        "tens of MB): install a C compiler")
    bundle = serialized_functions(folder, manifest) if bundle is None else bundle
    if fallback is None:
        return bundle[name]
    base = bundle[fallback["base"]]
    n = int(fallback["n"])
    if fallback["kind"] == "mapaccum":
        inner = base.mapaccum(f"{name}_acc", n, int(fallback.get("accumulated", 1)))
    elif "block" in fallback:   # a map of block-sample maps, as generated
        block = int(fallback["block"])
        inner = base.map(f"{name}_block", "serial", block, fallback["reduce_in"],
                         fallback["reduce_out"]).map(f"{name}_map", "serial", n // block,
                                                     fallback["reduce_in"],
                                                     fallback["reduce_out"])
    else:
        inner = base.map(f"{name}_map", "serial", n, fallback["reduce_in"],
                         fallback["reduce_out"])
    # Wrap so the fallback has the compiled Function's name, port names and shapes (broadcast
    # inputs such as ctrl and θ are single columns there, repeated here).
    sig = manifest["functions"][name]
    args = [ca.MX.sym(p["name"], *p["shape"]) for p in sig["inputs"]]
    call = [a if a.shape == inner.sparsity_in(i).shape else ca.repmat(a, 1, n)
            for i, a in enumerate(args)]
    outs = inner.call(call)
    if "outputs" in fallback:
        outs = [outs[k] for k in fallback["outputs"]]
    return ca.Function(name, args, outs, [p["name"] for p in sig["inputs"]],
                       [p["name"] for p in sig["outputs"]])


def _require_compiled() -> bool:
    return os.environ.get("ITOGEN_REQUIRE_COMPILED", "") not in ("", "0")


def load(name_or_dir: str | os.PathLike, *, require_compiled: bool | None = None,
         groups=None, cache_dir: str | os.PathLike | None = None) -> GeneratedModel:
    """Load a generated model by name (``generated/<name>``) or folder.

    Parameters
    ----------
    name_or_dir : str or path
        A built-in model name, or a folder written by ``itogen generate``.
    require_compiled : bool, optional
        Fail instead of falling back to the CasADi VM when the C cannot be compiled
        (default: ``ITOGEN_REQUIRE_COMPILED``).
    groups : iterable of str, optional
        The function groups compiled now, each into a library of its own, as many at once as
        there are cores (default: every group the manifest does not mark lazy). A function of
        any other group compiles its group on first use.
    cache_dir : path, optional
        The folder the C is compiled into, now and for a lazy group on first use (default:
        :func:`runtime.core.compile.cache_dir`, i.e. ``ITOGEN_CACHE_DIR`` or the user's cache).
    """
    folder = resolve_folder(name_or_dir)
    manifest = read_manifest(folder)
    lazy_groups = set(manifest.get("lazy_groups", []))
    eager = set(manifest["groups"]) - lazy_groups if groups is None else set(groups)
    unknown = sorted(eager - set(manifest["groups"]))
    if unknown:
        raise LoadError(f"{folder}: no function group {', '.join(map(repr, unknown))} (it has "
                        f"{', '.join(manifest['groups'])})")
    by_group: dict[str, list[str]] = {}
    for name, info in manifest["functions"].items():
        if info.get("compiled", True):
            by_group.setdefault(info["group"], []).append(name)
    now = sorted(g for g in eager if g in by_group)
    bundle: dict = {}                      # read once, if any function needs it

    def serialized(name):
        if not bundle:
            bundle.update(serialized_functions(folder, manifest))
        return load_serialized(folder, name, manifest, bundle=bundle)

    solvers = {k: serialized(k)
               for k, v in manifest["functions"].items() if not v.get("compiled", True)}
    require = _require_compiled() if require_compiled is None else require_compiled
    try:
        libraries = compile_groups(folder, manifest, now, cache_dir=cache_dir)
        functions = {name: ca.external(symbol(manifest, name), str(libraries[g]))
                     for g in now for name in by_group[g]}
        compiled = True
    except LoadError as exc:
        _fallback_warning(exc, require)
        libraries, compiled = {}, False
        functions = {name: serialized(name) for g in now
                     for name in by_group[g]}
    library = next(iter(libraries.values()), None)
    model = GeneratedModel(folder, manifest, {**functions, **solvers}, library,
                           compiled=compiled)
    model._libraries = {name: libraries[g] for g in libraries for name in by_group[g]}
    model._lazy = {name: g for g, names in by_group.items() if g not in now for name in names}
    model._require = require
    model._cache_dir = cache_dir
    model._bundle = bundle or None
    return model


def _fallback_warning(exc: LoadError, require: bool) -> None:
    """Raise when compiled code is required; else warn (Python shows a warning once per place
    and message, so a session that loads many models is told once)."""
    if require:
        raise LoadError(f"{exc} (ITOGEN_REQUIRE_COMPILED is set)") from exc
    warnings.warn(f"itogen: {exc}; using the serialized CasADi Functions (slower)",
                  FallbackWarning, stacklevel=3)


def prefetch(name_or_dir: str | os.PathLike, groups=(), *, eager: bool = True,
             cache_dir: str | os.PathLike | None = None) -> threading.Thread:
    """Compile a model's groups into the cache in a background thread — the compilers run in
    their own processes, as many at once as there are cores — so that a later :func:`load` or
    lazy call finds them ready (or waits for them). ``groups``: the lazy groups to compile too,
    beside the eager ones (``eager=False``: only ``groups``); ``cache_dir``: as :func:`load`
    takes it. Failures are left for that later call to report."""
    def work():
        try:
            folder = resolve_folder(name_or_dir)
            manifest = read_manifest(folder)
            lazy = set(manifest.get("lazy_groups", []))
            wanted = set(groups) | (set(manifest["groups"]) - lazy if eager else set())
            compiled = {v["group"] for v in manifest["functions"].values()
                        if v.get("compiled", True)}
            if compiler() is None:
                return
            compile_groups(folder, manifest, wanted & compiled, show=False,
                           cache_dir=cache_dir)
        except Exception:  # noqa: BLE001  (the foreground load reports it)
            pass

    thread = threading.Thread(target=work, name=f"prefetch {name_or_dir}", daemon=True)
    thread.start()
    return thread
