"""Campaigns: one task over many items (seeds, trials), in chunks, on local processes or Dask.

A campaign splits its items into chunks; one worker computes a chunk (its items in order) and
returns it whole. Every item's result depends only on the item, so the results are
bit-identical whatever the executor, chunk size, worker count or resumption. With a checkpoint
folder each finished chunk is written atomically by the client, so an interrupted campaign
resumes without redoing finished chunks.
"""

from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing
import os
import socket
import tempfile
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import closing
from pathlib import Path

import numpy as np

from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.folders import generated_root
from itogen.runtime.core.loader import GeneratedModel, load
from itogen.runtime.core.progress import Progress

EXECUTORS = ("auto", "processes", "serial", "dask")
#: "auto" starts local processes only for more serial work than this [s] (their start-up,
#: import and model load cost about half a second).
PARALLEL_MIN_SECONDS = 2.0
#: The progress display stays quiet for campaigns shorter than this [s].
PROGRESS_AFTER_SECONDS = 1.0
#: How long a client waits for a Dask scheduler before giving up.
SCHEDULER_TIMEOUT = "10s"
PROBE_TIMEOUT = 5.0
MANIFEST = "campaign.json"
_TEMP_PREFIX = ".tmp-"
_worker = threading.local()   # per worker thread: compiled callers are not thread-safe


# -- models in workers -------------------------------------------------------------------------


def model_reference(gen: GeneratedModel) -> tuple[str, str]:
    """What a task carries instead of a model: (name or folder, digest of the generated files).

    A built-in model travels by name, so a worker finds its own installed copy."""
    digest = hashlib.sha256(json.dumps(gen.manifest["files"], sort_keys=True).encode())
    builtin = (generated_root() / gen.name).resolve() == gen.folder.resolve()
    return (gen.name if builtin else str(gen.folder.resolve()), digest.hexdigest()[:16])


def worker_model(reference: tuple[str, str]) -> GeneratedModel:
    """``runtime.load`` once per worker thread; refuses generated code that differs from the
    client's (its numbers would too). The worker owns these models: a task is plain data so
    that it runs on any worker (another process, another machine), and no caller's object
    reaches it there."""
    models = _worker.__dict__.setdefault("models", {})
    if tuple(reference) not in models:
        gen = load(reference[0], groups=())   # each group compiled (or found) as it is used
        if model_reference(gen)[1] != reference[1]:
            raise ItogenError(f"worker's generated model {reference[0]!r} differs from the "
                              "client's; install the same itogen on every worker")
        models[tuple(reference)] = gen
    return models[tuple(reference)]


# -- results and checkpoints ---------------------------------------------------------------------


def _kind(value) -> str:
    """How a result value is stored in a checkpoint, to be restored exactly (bool before int:
    it is one)."""
    for kind, types in (("bool", bool), ("int", int), ("float", float), ("array", np.ndarray),
                        ("scalar", np.generic)):
        if isinstance(value, types) and not np.asarray(value).dtype.hasobject:
            return kind
    raise TypeError(f"a campaign result holds numpy arrays and numbers, not "
                    f"{type(value).__name__}")


_DECODE = {"bool": bool, "int": int, "float": float, "scalar": lambda a: a[()],
           "array": lambda a: a}


def _run_chunk(task, index: int, items: list) -> tuple[int, list]:
    """One chunk on one worker: the task over its items, in order."""
    results = [task(item) for item in items]
    for result in results:
        if not isinstance(result, dict):
            raise TypeError(f"a campaign task returns a dict, not {type(result).__name__}")
        for value in result.values():
            _kind(value)
    return index, results


def _atomic_write(path: Path, write) -> None:
    """Write through a temporary file in the same folder: readers see no file or all of it."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=_TEMP_PREFIX, suffix=path.suffix)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def fingerprint(task_key: str, items: list, chunk_size: int) -> str:
    """sha256 of what determines a campaign's chunks: the task, the items and the chunking."""
    text = json.dumps({"task": task_key, "items": items, "chunk_size": chunk_size},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


class Checkpoint:
    """A folder of finished chunks (``<fingerprint>-<index>.npz``, no pickles) and a manifest.

    Opening refuses a folder that holds something else; a folder that holds a campaign is
    continued only with ``resume``."""

    def __init__(self, folder, *, resume: bool):
        self.folder, self.resume, self.manifest = Path(folder), resume, None
        if self.folder.exists() and not self.folder.is_dir():
            raise ItogenError(f"checkpoint {self.folder} is not a folder")
        names = ([p.name for p in self.folder.iterdir() if not p.name.startswith(_TEMP_PREFIX)]
                 if self.folder.is_dir() else [])
        if names and MANIFEST not in names:
            raise ItogenError(f"checkpoint {self.folder} is not empty and holds no campaign; "
                              "use an empty folder")
        if MANIFEST in names:
            try:
                self.manifest = json.loads((self.folder / MANIFEST).read_text())
            except ValueError as exc:
                raise ItogenError(f"{self.folder / MANIFEST}: unreadable ({exc})") from exc

    def claim(self, fp: str, *, label: str, task_key: str, n_items: int,
              chunk_size: int) -> None:
        """Refuse another campaign's folder; write the manifest of a new one."""
        if self.manifest is not None:
            if self.manifest.get("fingerprint") != fp:
                m = self.manifest
                raise ItogenError(
                    f"checkpoint {self.folder} holds a different campaign ({m.get('label')!r}, "
                    f"{m.get('items')} items, chunk size {m.get('chunk_size')}); use an empty "
                    "folder, or delete it to start again")
            if not self.resume:     # checked after the fingerprint: --resume would not help
                raise ItogenError.naming(f"checkpoint {self.folder} already holds this "
                                         "campaign; pass {resume} to continue it, or use an "
                                         "empty folder")
            for stale in self.folder.glob(_TEMP_PREFIX + "*"):   # writes cut off by a kill
                stale.unlink(missing_ok=True)
            return
        self.folder.mkdir(parents=True, exist_ok=True)
        self.manifest = {"format": 1, "fingerprint": fp, "label": label,
                         "items": n_items, "chunk_size": chunk_size, "task_key": task_key}
        text = json.dumps(self.manifest, indent=1).encode()
        _atomic_write(self.folder / MANIFEST, lambda f: f.write(text))

    def _path(self, index: int) -> Path:
        return self.folder / f"{self.manifest['fingerprint'][:16]}-{index:05d}.npz"

    def write(self, index: int, items: list, results: list) -> None:
        arrays, schema = {}, []
        for result in results:
            schema.append([[name, _kind(value)] for name, value in result.items()])
            for value in result.values():
                arrays[f"a{len(arrays)}"] = np.asarray(value)
        arrays["schema"] = np.array(json.dumps({"items": items, "results": schema}))
        _atomic_write(self._path(index), lambda f: np.savez(f, **arrays))

    def read(self, index: int, items: list) -> list | None:
        """The chunk's results, or None if it is not finished."""
        path = self._path(index)
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["schema"]))
                values = iter(z[f"a{k}"] for k in range(len(z.files) - 1))
                results = [{name: _DECODE[kind](next(values)) for name, kind in entry}
                           for entry in meta["results"]]
        except (OSError, ValueError, KeyError) as exc:
            raise ItogenError(f"{path}: unreadable checkpoint chunk ({exc}); delete it to "
                              "recompute it") from exc
        if meta["items"] != items:
            raise ItogenError(f"{path}: holds items other than its chunk's; delete it")
        return results


# -- executors ---------------------------------------------------------------------------------


def local_cores() -> int:
    """Cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)


class _Serial:
    slots = 1

    def run(self, task, chunks: dict):
        for index, items in chunks.items():
            yield _run_chunk(task, index, items)


class _Processes:
    """Local processes, started fresh ("spawn"): each loads the compiled C itself, and no
    lock or thread of the client (BLAS pools, a Dask client) is inherited through fork."""

    def __init__(self, workers: int | None):
        self.slots = workers or local_cores()

    def run(self, task, chunks: dict):
        pool = ProcessPoolExecutor(max_workers=min(self.slots, len(chunks)),
                                   mp_context=multiprocessing.get_context("spawn"))
        try:
            futures = [pool.submit(_run_chunk, task, i, items) for i, items in chunks.items()]
            for future in as_completed(futures):
                yield future.result()
        except BrokenProcessPool as exc:
            raise ItogenError("a campaign worker process died; a script that runs campaigns "
                              "on processes needs `if __name__ == \"__main__\":` (or use "
                              "executor 'serial')") from exc
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _probe(address: str) -> None:
    """Fail at once, not after the client's timeout, when nothing listens at a TCP address."""
    from distributed.comm.addressing import parse_address, parse_host_port

    scheme, location = parse_address(address)
    if scheme in ("tcp", "tls"):
        socket.create_connection(parse_host_port(location), timeout=PROBE_TIMEOUT).close()


class _Auto:
    """The first chunk in-process; the rest on local processes only if, timed by it, they
    would run long enough to repay starting the processes."""

    def __init__(self, workers: int | None):
        self.slots = workers or local_cores()

    def run(self, task, chunks: dict):
        pending = iter(chunks.items())
        start = time.perf_counter()
        yield _run_chunk(task, *next(pending))
        rest = dict(pending)
        serial_rest = (time.perf_counter() - start) * len(rest)
        if self.slots > 1 and len(rest) > 1 and serial_rest > PARALLEL_MIN_SECONDS:
            yield from _Processes(self.slots).run(task, rest)
        else:
            yield from _Serial().run(task, rest)


class _Dask:
    """A dask.distributed client: of the scheduler at ``scheduler``, or of a loopback-only
    LocalCluster of ``workers`` single-threaded processes started for this campaign."""

    def __init__(self, scheduler: str | None, workers: int | None):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ItogenError.naming("{scheduler} and {workers} need Dask: install "
                                     "itogen[distributed]") from None
        self.cluster = None
        if scheduler is None:
            self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                        host="127.0.0.1", dashboard_address=None,
                                        silence_logs=logging.ERROR)
        try:
            if scheduler is not None:
                _probe(scheduler)
            self.client = Client(self.cluster or scheduler, timeout=SCHEDULER_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as exc:
            self.close()
            raise ItogenError(f"cannot reach the Dask scheduler at {scheduler!r} "
                              f"({str(exc).splitlines()[0]})") from None
        self.slots = max(sum(self.client.nthreads().values()), 1)

    def run(self, task, chunks: dict):
        from dask.distributed import as_completed as dask_completed

        futures = [self.client.submit(_run_chunk, task, i, items, pure=False)
                   for i, items in chunks.items()]
        try:
            for future in dask_completed(futures):
                yield future.result()
        finally:
            self.client.cancel(futures)

    def close(self) -> None:
        if getattr(self, "client", None) is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()


# -- the runner --------------------------------------------------------------------------------


def _check_options(executor, scheduler, workers, chunk_size, checkpoint, resume, task_key):
    if executor not in EXECUTORS:
        raise ItogenError(f"unknown executor {executor!r}; use one of {', '.join(EXECUTORS)}")
    if executor != "dask" and scheduler is not None:
        raise ItogenError("a scheduler address needs the dask executor")
    if executor == "dask" and (scheduler is None) == (workers is None):
        raise ItogenError("the dask executor needs a scheduler address or a worker count "
                          "(not both)")
    for name, value in (("workers", workers), ("chunk size", chunk_size)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                  or value < 1):
            raise ItogenError(f"{name} must be a positive integer, got {value!r}")
    if resume and checkpoint is None:
        raise ItogenError.naming("{resume} needs {checkpoint} DIR")
    if checkpoint is not None and task_key is None:
        raise ValueError("a checkpointed campaign needs a task_key")


def _executor(executor: str, scheduler, workers):
    if executor == "dask":
        return _Dask(scheduler, workers)
    if executor == "serial":
        return _Serial()
    return _Processes(workers) if executor == "processes" else _Auto(workers)


def run_campaign(task, items, *, task_key: str | None = None, chunk_size: int | None = None,
                 executor: str = "auto", scheduler: str | None = None,
                 workers: int | None = None, checkpoint=None, resume: bool = False,
                 progress: bool = True, label: str = "campaign") -> list:
    """``[task(item) for item in items]``, computed in chunks on the chosen executor.

    Parameters
    ----------
    task : callable
        A picklable module-level callable (or ``functools.partial`` of one with plain-data
        arguments) returning a dict of numpy arrays and numbers; it loads models itself
        (:func:`worker_model`).
    items : sequence
        JSON-serialisable items (seeds); one result each, in this order.
    task_key : str
        The task's identity (with the items and chunk size, the checkpoint's fingerprint);
        needed with ``checkpoint``.
    chunk_size : int, optional
        Items per chunk (default: about 4 chunks per worker; on resume, the checkpoint's).
    executor : {"auto", "processes", "serial", "dask"}
        ``processes``: local processes (``workers``, default one per core); ``auto``: the
        same once the first chunk, run in-process, shows the rest is worth it; ``serial``:
        in-process; ``dask``: the ``scheduler`` address, or a LocalCluster of ``workers``.
    checkpoint : path, optional
        Folder for finished chunks; ``resume`` computes only the chunks it does not hold.
    """
    items = list(items)
    _check_options(executor, scheduler, workers, chunk_size, checkpoint, resume, task_key)
    store = Checkpoint(checkpoint, resume=resume) if checkpoint is not None else None
    if chunk_size is None and store is not None and store.manifest is not None:
        chunk_size = store.manifest["chunk_size"]
    runner = None if chunk_size is not None else _executor(executor, scheduler, workers)
    try:
        size = chunk_size or max(1, -(-len(items) // (4 * runner.slots)))
        chunks = [items[i:i + size] for i in range(0, len(items), size)]
        done = {}
        if store is not None:
            store.claim(fingerprint(task_key, items, size), label=label, task_key=task_key,
                        n_items=len(items), chunk_size=size)
            done = {i: r for i, c in enumerate(chunks) if (r := store.read(i, c)) is not None}
        todo = {i: c for i, c in enumerate(chunks) if i not in done}
        if todo and runner is None:
            runner = _executor(executor, scheduler, workers)
        with Progress(len(chunks), label, enabled=progress,
                      min_seconds=PROGRESS_AFTER_SECONDS) as bar:
            bar.done = len(done)
            if todo:
                with closing(runner.run(task, todo)) as finished:
                    for index, results in finished:
                        if store is not None:
                            store.write(index, chunks[index], results)
                        done[index] = results
                        bar.step(f"chunk {index + 1}")
    finally:
        if isinstance(runner, _Dask):
            runner.close()
    return [result for i in range(len(chunks)) for result in done[i]]


# -- command line ------------------------------------------------------------------------------
