"""Independent evaluations of compiled code spread over threads.

A compiled function's fast callable (``gen.fast``) has its own buffers and is not thread-safe,
but its call releases the GIL. Given one callable per thread, :func:`spread` evaluates items on
all of them at once and returns what one callable would have returned, in the items' order."""

from __future__ import annotations

import os
import queue
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np

#: Threads at most (beyond this, two cores' worth of C is what the machines have).
THREADS = 4
#: States a thread takes at least in :func:`batch` (a thread's start and join cost what ~100
#: of the Panda's psi evaluations do).
MIN_STATES = 1000


def threads_available() -> int:
    """The cores this process may run on, at most :data:`THREADS`."""
    return max(1, min(len(os.sched_getaffinity(0)), THREADS))


def spread(kernels: Sequence, value: Callable, items) -> list:
    """``value(kernel, item)`` for each of ``items``, on as many threads as ``kernels`` (one
    kernel per thread at a time); the results in the items' order."""
    items = list(items)
    if len(kernels) < 2 or len(items) < 2:
        return [value(kernels[0], item) for item in items]
    idle = queue.SimpleQueue()
    for kernel in kernels:
        idle.put(kernel)

    def one(item):
        kernel = idle.get()
        try:
            return value(kernel, item)
        finally:
            idle.put(kernel)

    with ThreadPoolExecutor(min(len(kernels), len(items))) as pool:
        return list(pool.map(one, items))


def batch(kernels: Sequence, args) -> list[np.ndarray]:
    """``kernels[0].call_batch(args)`` on as many threads as ``kernels`` (compiled
    :class:`~runtime.core.fastcall.FastFunction` s of one function, each with its buffers):
    the N states cut into runs of at least :data:`MIN_STATES`, each run written by one kernel
    into its rows of the outputs. The same numbers as one kernel's batch, in the same order."""
    first = kernels[0]
    count = first.batch_count(args)
    runs = min(len(kernels), count // MIN_STATES)
    if runs < 2 or not hasattr(first, "batch_outputs"):
        return first.call_batch(args)
    outs, batched = first.batch_outputs(count), first.batched(args)
    edges = np.linspace(0, count, runs + 1).astype(int)

    def one(kernel, lo, hi):
        kernel.call_batch(tuple(np.asarray(a)[lo:hi] if b else a for a, b in zip(args, batched)),
                          out=[o[lo:hi] for o in outs])

    with ThreadPoolExecutor(runs) as pool:
        for done in [pool.submit(one, k, lo, hi)
                     for k, lo, hi in zip(kernels, edges[:-1], edges[1:])]:
            done.result()
    return outs
