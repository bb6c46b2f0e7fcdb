"""runtime/core/threads.py: items spread over one kernel per thread come back in order, equal
to one kernel's, and no kernel is ever used by two threads at once."""

from __future__ import annotations

import threading
import time

from itogen.runtime.core.threads import spread, threads_available


class Kernel:
    """A callable that records whether another thread entered it while it was busy."""

    def __init__(self):
        self.busy, self.clashes, self.lock = False, 0, threading.Lock()

    def __call__(self, x):
        with self.lock:
            if self.busy:
                self.clashes += 1
            self.busy = True
        time.sleep(0.002)
        self.busy = False
        return x * x


def test_items_come_back_in_order_and_no_kernel_is_shared():
    kernels = [Kernel(), Kernel()]
    items = list(range(25))
    assert spread(kernels, lambda k, x: k(x), items) == [x * x for x in items]
    assert [k.clashes for k in kernels] == [0, 0]


def test_one_kernel_or_one_item_runs_on_the_callers_thread():
    caller = threading.get_ident()
    seen = spread([Kernel()], lambda k, x: threading.get_ident(), range(3))
    assert seen == [caller] * 3
    assert spread([Kernel(), Kernel()], lambda k, x: threading.get_ident(), [0]) == [caller]
    assert 1 <= threads_available()
