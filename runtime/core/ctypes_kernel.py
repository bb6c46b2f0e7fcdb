"""The call extension's ``Kernel`` calls through ctypes, for a Python without ``Python.h``
(see :mod:`runtime.core.fastcall`): ~9 µs a call instead of ~1."""

from __future__ import annotations

import ctypes

import numpy as np


class CtypesKernel:
    """The extension's ``Kernel`` calls (``call_into``, ``batch_into``: the same arguments,
    sparse outputs scattered dense) through ctypes: the fallback without ``Python.h``."""

    def __init__(self, address, in_sizes, outputs, n_arg, n_res, n_iw, n_w):
        ptr = ctypes.POINTER(ctypes.c_void_p)
        self._f = ctypes.CFUNCTYPE(ctypes.c_int, ptr, ptr, ctypes.c_void_p, ctypes.c_void_p,
                                   ctypes.c_int)(address)
        self._in = list(in_sizes)
        self._outs = [(rows * cols, None if scatter is None else np.asarray(scatter))
                      for rows, cols, scatter in outputs]
        self._scratch = [None if idx is None else np.empty(max(idx.size, 1))
                         for _, idx in self._outs]
        self._arg = (ctypes.c_void_p * max(n_arg, 1))()
        self._res = (ctypes.c_void_p * max(n_res, 1))()
        self._iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(n_w, 1))
        self._work = (self._iw.ctypes.data, self._w.ctypes.data)
        self._bound_in = [np.zeros(max(size, 1)) for size in self._in]
        self._bound_out = [np.zeros(max(size if idx is None else idx.size, 1))
                           for size, idx in self._outs]
        self._bound_arg = (ctypes.c_void_p * max(n_arg, 1))(
            *[b.ctypes.data for b in self._bound_in])
        self._bound_res = (ctypes.c_void_p * max(n_res, 1))(
            *[b.ctypes.data for b in self._bound_out])

    def _take(self, count, inputs, outputs, batch):
        def check(a, size, what, shared_ok):
            a = np.asarray(np.float64(a) if isinstance(a, float) else a)
            if a.dtype != np.float64 or not (a.flags.c_contiguous if batch
                                             else a.flags.f_contiguous):
                raise ValueError(f"{what}: not a contiguous buffer of doubles")
            if not (a.size == count * size or (shared_ok and a.size == size)):
                raise ValueError(f"{what}: {a.size} doubles, expected {count * size}")
            return a, (0 if shared_ok and a.size == size and count > 1 else size)

        ins = [check(a, size, f"input {i}", True) for i, (a, size) in
               enumerate(zip(inputs, self._in))]
        outs = [None if o is None else check(o, size, f"output {j}", False)
                for j, (o, (size, _)) in enumerate(zip(outputs, self._outs))]
        if any(o is not None and not o[0].flags.writeable for o in outs):
            raise ValueError("an output is not writable")
        return ins, outs

    def _evaluate(self, ins, outs, k):
        for i, (a, stride) in enumerate(ins):
            self._arg[i] = a.ctypes.data + 8 * k * stride
        for j, o in enumerate(outs):
            scratch = self._scratch[j]
            self._res[j] = (None if o is None else scratch.ctypes.data if scratch is not None
                            else o[0].ctypes.data + 8 * k * o[1])
        status = self._f(self._arg, self._res, *self._work, 0)
        for j, o in enumerate(outs):
            size, idx = self._outs[j]
            if o is not None and idx is not None:
                dense = o[0].reshape(-1, order="A")[k * size:(k + 1) * size]   # a view
                dense[:] = 0
                dense[idx] = self._scratch[j][:idx.size]
        return status

    def call_into(self, inputs, outputs):
        """One call through buffers bound at load (making a ctypes pointer costs ~2.6 µs, a
        copy 0.2): the inputs are copied in, the outputs copied out."""
        if len(inputs) != len(self._in) or len(outputs) != len(self._outs):
            raise TypeError(f"expected {len(self._in)} inputs and {len(self._outs)} outputs")
        for i, (a, buffer) in enumerate(zip(inputs, self._bound_in)):
            if isinstance(a, float) and buffer.size == 1:
                buffer[0] = a
                continue
            a = np.asarray(a)
            if a.dtype != np.float64 or a.size != buffer.size or not a.flags.f_contiguous:
                raise ValueError(f"input {i}: not {buffer.size} F-contiguous doubles")
            buffer[:] = a.reshape(-1, order="F")
        status = self._f(self._bound_arg, self._bound_res, *self._work, 0)
        for j, (o, buffer, (size, idx)) in enumerate(zip(outputs, self._bound_out,
                                                           self._outs)):
            if o is None:
                continue
            if (o.dtype != np.float64 or o.size != size or not o.flags.f_contiguous
                    or not o.flags.writeable):
                raise ValueError(f"output {j}: not {size} writable F-contiguous doubles")
            flat = o.reshape(-1, order="F")
            if idx is None:
                flat[:] = buffer
            else:
                flat[:] = 0
                flat[idx] = buffer[:idx.size]
        return status

    def batch_into(self, count, inputs, outputs):
        ins, outs = self._take(count, inputs, outputs, batch=True)
        for k in range(count):
            status = self._evaluate(ins, outs, k)
            if status:
                return status, k
        return 0, -1
