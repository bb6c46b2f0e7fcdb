"""Independent evaluations of compiled code spread over threads.

A compiled function's fast callable (``gen.fast``) has its own buffers and is not thread-safe,
but its call releases the GIL. Given one callable per thread, :func:`spread` evaluates items on
all of them at once and returns what one callable would have returned, in the items' order."""

from __future__ import annotations

import os
import queue
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

#: Threads at most (beyond this, two cores' worth of C is what the machines have).
THREADS = 4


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
