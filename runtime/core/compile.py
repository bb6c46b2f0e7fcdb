"""Compiling a generated folder's C sources into the cache, once per content: the flags, the
cache location, one compile at a time per library (across threads and processes), and the
call extension (runtime/c/pycall.c).

Every function that compiles takes ``cache_dir=`` (keyword-only): the folder to compile into,
for a caller that wants a cache of its own (``itogen bench`` times a cold compile in an empty
one). Without it, :func:`cache_dir` says where: ``ITOGEN_CACHE_DIR``, else the user's cache.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.resources
import json
import os
import platform
import shutil
import subprocess
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

from itogen.runtime.core.errors import ItogenError


class LoadError(ItogenError):
    """A generated folder is missing, corrupted, mismatched or cannot be compiled."""


COMPILE_FLAGS = ("-O3", "-fPIC", "-shared", "-std=c99")
#: A source larger than this is compiled at -O1 (unless GROUP_OPT says otherwise): its -O3
#: takes twice the time and buys nothing measurable, while a small file's -O3 is cheap and can
#: pay (the Phantom's 46 kB closed loop: 580 k samples/s at -O3, 551 k at -O1, with
#: -march=native 605 k and 551 k).
LARGE = 512_000
LARGE_OPT = "-O1"
#: A source larger than this is compiled at -Og: GCC's register allocation at -O1 on CasADi's
#: straight-line functions grows faster than the file. Panda's 5.9 MB Chapter 5 adjoint,
#: compile seconds / its 10⁴-sample sweep: -O1 157 / 15 (125 s of the compile allocating
#: registers), -Og 52 / 12, -O0 13.5 / 36 (-O1 -fno-tree-ter: 148 s); two compiles at a time.
HUGE = 3_000_000
HUGE_OPT = "-Og"
#: Added to LARGE_OPT: -O1 vectorizes no loop, and the few loops of a large file are its
#: matrix products (the chained mse step's dense Φ Σ Φᵀ …: Panda's 10⁴-sample horizon 4.3 →
#: 2.2 s); its straight-line kernels have no loops, so the compile takes as long.
LARGE_EXTRA = "-ftree-loop-vectorize"
#: Optimisation per group where -O1 would lose speed, measured on Panda (gcc 12, this
#: machine's AMD EPYC, each file alone on a core, before kernels.c took the kernels out of the
#: group files). Compile seconds at -O1 / -O3 and what they run:
#:
#: - control_fixed 11.7 / 27.0, control_lyapunov 10.1 / 21.7, control_thesis 12.8 / 22.7,
#:   observer 12.3 / 17.7: the closed loop (21.2 k samples/s at both), ekf_propagate (33.8 /
#:   33.6 µs) and ekf_correct (13.2 / 13.3 µs) run as fast at -O1;
#: - dynamics 7.7 / 17.7 (with -march=native: psi 0.99 / 0.98 µs, M 0.54 / 0.56 µs,
#:   psi_jac 4.5 / 3.7 µs);
#: - force 13.6 / 31.8, but force_observer_step 79 / 67 µs and force_filter_nll 21.8 /
#:   19.4 ms: -O3 (its fit calls the likelihood ~10³ times);
#: - gain 3.2 / 2.7 and estimation: -O3 (nothing to gain / not measured);
#: - sensitivity (the Phantom's): 11.7 / 17.0 s, a horizon 0.23 / 0.22 s: -O1.
GROUP_OPT = {"force": "-O3", "gain": "-O3", "estimation": "-O3"}
#: Added where the compiler takes it: the library is built on the machine that runs it, for
#: its CPU (AVX and so on; the results are bitwise the same: -std=c99 keeps a*b+c unfused).
#: Panda's psi 1.29 → 0.90 µs, M 0.69 → 0.50 µs at -O3. The cache key carries the CPU.
NATIVE = "-march=native"


def source_flags(folder: Path, source: str, toolchain: Toolchain | None = None) -> list[str]:
    """The flags the loader compiles one generated source with, to an object file
    (COMPILE_FLAGS but ``-shared``; GROUP_OPT's level, else HUGE_OPT above HUGE bytes and
    LARGE_OPT above LARGE; NATIVE where the compiler takes it). ``toolchain``: the compiler's,
    found in the default cache when not given."""
    toolchain = toolchain or Toolchain.find()
    size = (folder / source).stat().st_size
    opt = GROUP_OPT.get(source[:-2]) or (
        HUGE_OPT if size > HUGE else LARGE_OPT if size > LARGE else None)
    flags = [opt if (opt and f.startswith("-O")) else f for f in COMPILE_FLAGS if f != "-shared"]
    extra = [LARGE_EXTRA] if opt == LARGE_OPT and toolchain.takes(LARGE_EXTRA) else []
    return flags + extra + ([NATIVE] if toolchain.takes(NATIVE) else [])


@dataclass(frozen=True)
class Toolchain:
    """The C compiler a build uses, which of the optional flags (:data:`NATIVE`,
    :data:`LARGE_EXTRA`) it takes, and the CPU it builds for. Probing a flag runs the compiler
    (tens of ms), so the answer is kept in the compile cache beside the libraries
    (``toolchain/<key>.json``, keyed by the compiler's path, size and time, and the CPU) and a
    caller that compiles several things finds it once and passes it on."""

    cc: str | None
    taken: tuple[str, ...] = ()
    cpu: str = ""

    def takes(self, flag: str) -> bool:
        return flag in self.taken

    @classmethod
    def find(cls, cache: str | os.PathLike | None = None) -> Toolchain:
        """The toolchain of ``$CC`` (or ``cc``), read from ``cache`` (default
        :func:`cache_dir`) or probed and written there."""
        cc, cpu = compiler(), _cpu()
        if cc is None:
            return cls(None, (), cpu)
        st = Path(cc).stat()
        key = hashlib.sha256(json.dumps([os.path.realpath(cc), st.st_size, st.st_mtime_ns,
                                         cpu]).encode()).hexdigest()[:16]
        path = cache_dir(cache) / "toolchain" / f"{key}.json"
        with contextlib.suppress(OSError, ValueError, KeyError):
            return cls(cc, tuple(json.loads(path.read_text())["taken"]), cpu)
        found = cls(cc, tuple(f for f in (NATIVE, LARGE_EXTRA) if _probe(cc, f)), cpu)
        with contextlib.suppress(OSError):
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps({"cc": cc, "taken": list(found.taken)}))
            os.replace(tmp, path)
        return found


def _probe(cc: str, flag: str) -> bool:
    """Whether ``cc`` compiles with ``flag`` (GCC and Clang take :data:`NATIVE`)."""
    probe = subprocess.run([cc, flag, "-x", "c", "-c", "-o", os.devnull, "-"],
                           input="int main(void) { return 0; }\n", capture_output=True,
                           text=True)
    return probe.returncode == 0


def _required_compiler() -> str:
    """:func:`compiler`, or a LoadError naming what was looked for."""
    cc = compiler()
    if cc is None:
        raise LoadError(f"no C compiler found (CC={os.environ.get('CC', 'cc')!r})")
    return cc


def _key(parts: list, toolchain: Toolchain) -> str:
    """A cache key of what a build depends on, and of the CPU when it is built for it."""
    cpu = [toolchain.cpu] if toolchain.takes(NATIVE) else []
    return hashlib.sha256(json.dumps(parts + cpu).encode()).hexdigest()[:20]


def _cpu() -> str:
    """What a library built with :data:`NATIVE` is built for: the machine and the CPU's
    model and feature flags (Linux), so that a cache shared by two machines keeps both."""
    text = ""
    with contextlib.suppress(OSError):
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        text = "\n".join(sorted({line for line in lines
                                  if line.startswith(("model name", "flags"))}))
    return hashlib.sha256(f"{platform.machine()}\n{text}".encode()).hexdigest()[:16]


def cache_dir(given: str | os.PathLike | None = None) -> Path:
    """The compile cache: ``given``, else ``ITOGEN_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/itogen``, else ``~/.cache/itogen``."""
    if given is not None:
        return Path(given)
    if os.environ.get("ITOGEN_CACHE_DIR"):
        return Path(os.environ["ITOGEN_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "itogen"


#: :func:`cache_dir` under another name, for the functions whose ``cache_dir=`` keyword
#: hides it.
_cache_root = cache_dir


def compiler() -> str | None:
    """The C compiler: ``$CC`` or ``cc``, if it can be found."""
    return shutil.which(os.environ.get("CC", "cc"))


#: One lock per library being compiled in this process: a second caller (e.g. a background
#: prefetch and the job that needs the library) waits for the first instead of compiling too.
#: Across processes, a file lock in the cache's ``locks`` folder does the same
#: (:func:`file_lock`).
_compile_locks: dict[Path, threading.Lock] = {}
_locks_lock = threading.Lock()


@contextlib.contextmanager
def file_lock(path: Path):
    """An exclusive lock on ``path`` (created if need be) held for the block, across
    processes: ``flock``, which the system releases when its holder dies, so a process killed
    while compiling blocks no one. Where there is no ``fcntl`` (Windows) the block runs
    unlocked, as before."""
    try:
        import fcntl
    except ImportError:                                   # pragma: no cover - not POSIX
        yield
        return
    with open(path, "a+") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _build_prefix(target: Path) -> str:
    """The prefix of the temporary build folders of ``target``: only a holder of its lock
    makes one, so one that is there when the lock is taken was left by a killed process."""
    return f".{target.name}.build-"


def compile_library(folder: Path, manifest: dict, groups: list[str] | None = None, *,
                    show: bool = True, cache_dir: str | os.PathLike | None = None,
                    toolchain: Toolchain | None = None) -> Path:
    """Compile the C sources of ``groups`` (default: all groups not compiled lazily) once into
    the cache (``cache_dir``, default :func:`cache_dir`); return the shared library.
    ``show``: a progress bar while compiling; ``toolchain``: found in the cache if not given."""
    cc = _required_compiler()
    toolchain = toolchain or Toolchain.find(cache_dir)
    lazy = set(manifest.get("lazy_groups", []))
    wanted = set(groups) if groups is not None else set(manifest["groups"]) - lazy
    sources = sorted(name for name in manifest["files"]
                     if name.endswith(".c") and name[:-2] in wanted)
    kernels = manifest.get("kernels")                 # every library links them (kernels.c)
    linked = sources + ([kernels["file"]] if kernels else [])
    key = _key([[s, manifest["files"][s], source_flags(folder, s, toolchain)] for s in linked]
               + [cc, *COMPILE_FLAGS], toolchain)
    stem = manifest["model"] + ("" if groups is None else "_" + "_".join(sorted(wanted)))
    root = _cache_root(cache_dir)
    target = root / f"{manifest['model']}-{key}" / f"lib{stem}.so"

    def build(folder_: Path, tmp: Path) -> None:
        objects = _compile_objects(cc, folder, sources, folder_, show=show,
                                   toolchain=toolchain)
        if kernels:
            objects.append(str(kernels_object(folder, manifest, cache_dir=root,
                                              toolchain=toolchain)))
        _run([cc, *COMPILE_FLAGS, "-o", str(tmp), *objects, "-lm"], f"linking {folder}")

    return _build_once(target, build, root)


def kernels_object(folder: Path, manifest: dict, *,
                   cache_dir: str | os.PathLike | None = None,
                   toolchain: Toolchain | None = None) -> Path | None:
    """The model's ``kernels.c`` compiled once into the cache (``cache_dir``, default
    :func:`cache_dir`; an object file every group's library links); None when the model has
    no shared kernels."""
    kernels = manifest.get("kernels")
    if not kernels:
        return None
    cc = _required_compiler()
    toolchain = toolchain or Toolchain.find(cache_dir)
    source, flags = kernels["file"], source_flags(folder, kernels["file"], toolchain)
    key = _key([source, manifest["files"][source], flags, cc], toolchain)
    root = _cache_root(cache_dir)
    target = root / f"{manifest['model']}-{key}" / "kernels.o"

    def build(_folder: Path, tmp: Path) -> None:
        _run([cc, *flags, "-c", "-o", str(tmp), str(folder / source)], f"compiling {source}")

    return _build_once(target, build, root)


def compile_groups(folder: Path, manifest: dict, groups, *, show: bool = True,
                   cache_dir: str | os.PathLike | None = None) -> dict[str, Path]:
    """Each of ``groups`` compiled into a library of its own (:func:`compile_library`, into
    ``cache_dir``), as many at once as there are cores; their paths by group. A library is
    the unit the cache shares: a command that needs two groups and one that needs one of them
    compile it once."""
    from concurrent.futures import ThreadPoolExecutor

    from itogen.runtime.core.progress import Progress

    groups = list(dict.fromkeys(groups))       # in the order given: the first needed first
    _required_compiler()
    root = _cache_root(cache_dir)
    toolchain = Toolchain.find(root)
    bar = Progress(len(groups), f"compiling {folder.name}", enabled=show, min_seconds=1.0)
    out = {}
    with ThreadPoolExecutor(max_workers=max(1, min(len(groups), os.cpu_count() or 1))) as pool:
        if groups and manifest.get("kernels"):      # first: every library links it
            pool.submit(kernels_object, folder, manifest, cache_dir=root, toolchain=toolchain)
        futures = {g: pool.submit(compile_library, folder, manifest, [g], show=False,
                                  cache_dir=root, toolchain=toolchain)
                   for g in groups}
        try:
            for group, future in futures.items():
                bar.running(f"{group}.c")
                out[group] = future.result()
                bar.step()
        finally:
            bar.close()
    return out


def _build_once(target: Path, build, root: Path) -> Path:
    """``target``, built by ``build(folder, tmp)`` (which writes ``tmp`` in the temporary
    ``folder``) unless it is in the cache ``root`` already; once across threads and
    processes."""
    with _locks_lock:
        lock = _compile_locks.setdefault(target, threading.Lock())
    if target.is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    locks = root / "locks"                   # kept apart: a library's folder holds only it
    locks.mkdir(parents=True, exist_ok=True)
    with lock, file_lock(locks / f"{target.parent.name}-{target.name}.lock"):
        if target.is_file():                  # another thread or process compiled it
            return target
        for stale in target.parent.glob(_build_prefix(target) + "*"):
            shutil.rmtree(stale, ignore_errors=True)
        with tempfile.TemporaryDirectory(dir=target.parent,
                                         prefix=_build_prefix(target)) as build_dir:
            tmp = Path(build_dir) / target.name
            build(Path(build_dir), tmp)
            os.replace(tmp, target)  # atomic: a concurrent loader sees no file or the whole one
    return target


#: The Python extension that calls generated C on numpy buffers (runtime/c/pycall.c).
EXTENSION = "_itogen_call"


def compile_extension(*, cache_dir: str | os.PathLike | None = None) -> Path:
    """Build :data:`EXTENSION` against this Python's and numpy's headers into the cache
    (``cache_dir``, default :func:`cache_dir`; once per source, compiler, Python and numpy);
    return the module file. LoadError where it cannot be built (no compiler, no
    ``Python.h``): the caller falls back to ctypes."""
    import sysconfig

    import numpy

    include = sysconfig.get_paths()["include"]
    if not (Path(include) / "Python.h").is_file():
        raise LoadError(f"no Python.h in {include} (install Python's development headers)")
    flags = ["-O2", "-fPIC", "-shared", "-std=c99", f"-I{include}", f"-I{numpy.get_include()}"]
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    return _build_source("pycall", f"{EXTENSION}{suffix}", flags, [suffix, numpy.__version__],
                         cache_dir, folder=EXTENSION)


def compile_helper(name: str | Path, *, cache_dir: str | os.PathLike | None = None,
                   also: tuple[str, ...] = ()) -> Path:
    """The hand-written ``runtime/c/<name>.c`` and those ``also`` names (C99; each ``.h``
    beside it), or the C file ``name``, as a shared library in the cache (once per source,
    compiler and CPU)."""
    toolchain = Toolchain.find(cache_dir)
    flags = ["-O3", "-fPIC", "-shared", "-std=c99"] + ([NATIVE] * toolchain.takes(NATIVE))
    file = f"lib{name if isinstance(name, str) else name.stem}.so"
    return _build_source(name, file, flags, [toolchain.cpu], cache_dir,
                         header=isinstance(name, str), also=also)


def _build_source(name: str | Path, file: str, flags: list[str], extra: list, cache_dir, *,
                  folder: str | None = None, header: bool = False, also: tuple = ()) -> Path:
    """runtime/c/<name>.c and those ``also`` compiled into <cache>/<folder>-<key>/<file>,
    keyed by the sources (and headers), the compiler, ``flags`` and ``extra``."""
    cc, here = _required_compiler(), Path(str(importlib.resources.files("itogen.runtime") / "c"))
    sources = [name if isinstance(name, Path) else here / f"{name}.c"] + [
        here / f"{other}.c" for other in also]
    texts = [t for i, c in enumerate(sources) for t in (
        [c.read_text()] + ([c.with_suffix(".h").read_text()] if header or i else []))]
    key = hashlib.sha256(json.dumps([*texts, cc, flags, *extra]).encode()).hexdigest()[:20]
    root, what = _cache_root(cache_dir), f"compiling {sources[0].name}"
    return _build_once(root / f"{folder or sources[0].stem}-{key}" / file, lambda _folder, tmp:
                       _run([cc, *flags, "-o", str(tmp), *map(str, sources), "-lm"], what), root)


def _run(cmd: list[str], what: str) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        first = (proc.stderr.strip().splitlines() or ["(no output)"])[0]
        raise LoadError(f"{what} failed: {first}")


def _compile_objects(cc: str, folder: Path, sources: list[str], build: Path, *,
                     show: bool = True, toolchain: Toolchain | None = None) -> list[str]:
    """Compile each source to an object file, as many at once as there are cores."""
    from itogen.runtime.core.progress import Progress

    pending = list(sources)
    running: list[tuple[subprocess.Popen, str]] = []
    objects, failure = [], None
    bar = Progress(len(sources), f"compiling {folder.name}", enabled=show, min_seconds=1.0)
    while pending or running:
        while pending and len(running) < (os.cpu_count() or 1):
            src = pending.pop(0)
            obj = str(build / (Path(src).stem + ".o"))
            cmd = [cc, *source_flags(folder, src, toolchain), "-c", "-o", obj,
                   str(folder / src)]
            running.append((subprocess.Popen(cmd, stdout=subprocess.DEVNULL,
                                             stderr=subprocess.PIPE, text=True), src))
            objects.append(obj)
        proc, src = running.pop(0)
        bar.running(src)
        _, err = proc.communicate()
        bar.step()
        if proc.returncode != 0 and failure is None:
            failure = f"compiling {folder / src} failed: " + (err.strip().splitlines()
                                                                 or ["(no output)"])[0]
    bar.close()
    if failure:
        raise LoadError(failure)
    return objects
