"""Call compiled generated functions on numpy arrays without copying through CasADi's DM.

CasADi's Python layer converts every numpy input to a DM element by element (≈ 50 ns a
double), which dominates a chunk of 10⁴ samples. The generated C has a plain calling
convention — ``int f(const double** arg, double** res, long long* iw, double* w, int mem)`` —
so ctypes can hand it numpy buffers directly. Each :class:`FastFunction` owns its work arrays:
use one per thread.
"""

from __future__ import annotations

import ctypes
from functools import cache
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

if TYPE_CHECKING:   # the loader imports this module
    from runtime.core.loader import GeneratedModel

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)
_INT = ctypes.c_longlong  # casadi_int of the generated code ("long long int")


@cache
def _library(path: str) -> ctypes.CDLL:
    return ctypes.CDLL(path)


class _Ports:
    """Calling by port name, as CasADi does: inputs by position give the outputs as a list,
    inputs by name (every one, ``f(x=…, theta=…)``) give them as a dict by output name."""

    name: str
    in_names: tuple[str, ...]
    out_names: tuple[str, ...]

    def __call__(self, *args, **kwargs):
        if not kwargs:
            return self.call(args)
        if args:
            raise TypeError(f"{self.name}: give its inputs by position or by name, not both")
        unknown = sorted(set(kwargs) - set(self.in_names))
        missing = [k for k in self.in_names if k not in kwargs]
        if unknown or missing:
            raise TypeError(f"{self.name} takes {', '.join(self.in_names)}"
                            + (f"; unknown: {', '.join(unknown)}" if unknown else "")
                            + (f"; missing: {', '.join(missing)}" if missing else ""))
        return dict(zip(self.out_names, self.call([kwargs[k] for k in self.in_names])))


def _port_names(fn: ca.Function) -> tuple[tuple[str, ...], tuple[str, ...]]:
    return tuple(fn.name_in()), tuple(fn.name_out())


class FastFunction(_Ports):
    """A compiled generated function called on numpy arrays; returns dense float arrays.

    Inputs must have the Function's dense shape (a vector may be given 1-D, a scalar as a
    float), by position or by port name (:class:`_Ports`). Outputs come back dense, in the
    Function's shapes, with vectors flattened to 1-D.
    """

    def __init__(self, library: str, fn: ca.Function):
        self.name = fn.name()
        self.in_names, self.out_names = _port_names(fn)
        lib = _library(str(library))
        self._f = getattr(lib, self.name)
        self._f.argtypes = [ctypes.POINTER(_DOUBLE_P), ctypes.POINTER(_DOUBLE_P),
                            ctypes.POINTER(_INT), _DOUBLE_P, ctypes.c_int]
        self._f.restype = ctypes.c_int
        sizes = [_INT() for _ in range(4)]
        getattr(lib, f"{self.name}_work")(*[ctypes.byref(s) for s in sizes])
        n_arg, n_res, n_iw, n_w = (s.value for s in sizes)
        self._arg = (_DOUBLE_P * max(n_arg, 1))()
        self._res = (_DOUBLE_P * max(n_res, 1))()
        self._iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(n_w, 1))
        self.in_shapes = [fn.sparsity_in(i).shape for i in range(fn.n_in())]
        for i, sp in enumerate(fn.sparsity_in(i) for i in range(fn.n_in())):
            if sp.nnz() != sp.numel():
                raise ValueError(f"{self.name}: input {fn.name_in(i)} is sparse; "
                                 "call the CasADi Function instead")
        self._out = []
        for i in range(fn.n_out()):
            sp = fn.sparsity_out(i)
            rows, cols = sp.get_triplet()
            self._out.append((sp.shape, sp.nnz(), np.array(rows), np.array(cols)))
        # Bound once: a buffer per input and output, and the pointer arrays that point at them
        # and at the work arrays (numpy's ctypes pointers cost ~3 µs each to make: made per
        # call they were most of a small function's call).
        self._inputs = [np.zeros(shape, order="F") for shape in self.in_shapes]
        self._flat = [buffer.reshape(-1, order="F") for buffer in self._inputs]   # views
        self._outputs = [np.empty(max(nnz, 1)) for _, nnz, _, _ in self._out]
        for i, buffer in enumerate(self._inputs):
            self._arg[i] = buffer.ctypes.data_as(_DOUBLE_P)
        for i, buffer in enumerate(self._outputs):
            self._res[i] = buffer.ctypes.data_as(_DOUBLE_P)
        self._iw_p = self._iw.ctypes.data_as(ctypes.POINTER(_INT))
        self._w_p = self._w.ctypes.data_as(_DOUBLE_P)

    def call(self, args) -> list[np.ndarray]:
        """The outputs for the inputs ``args`` in port order (copied into the bound input
        buffers; the outputs are new arrays)."""
        if len(args) != len(self.in_shapes):
            raise TypeError(f"{self.name} takes {len(self.in_shapes)} inputs, got {len(args)}")
        for i, (a, buffer, flat) in enumerate(zip(args, self._inputs, self._flat)):
            if type(a) is np.ndarray and a.ndim == 1 and a.size == flat.size:
                flat[:] = a                                  # a vector: the common case
                continue
            a = np.asarray(a, dtype=float)
            if a.size != buffer.size:
                shape = buffer.shape
                raise ValueError(f"{self.name}: input {i} has {a.size} values, expected "
                                 f"{shape[0]} × {shape[1]}")
            buffer[...] = a if a.shape == buffer.shape else a.reshape(buffer.shape, order="F")
        status = self._f(self._arg, self._res, self._iw_p, self._w_p, 0)
        if status != 0:
            raise RuntimeError(f"{self.name} returned {status}")
        return [self._dense(b[:spec[1]].copy(), *spec) for b, spec in zip(self._outputs,
                                                                           self._out)]

    @staticmethod
    def _dense(values, shape, nnz, rows, cols):
        if nnz == shape[0] * shape[1]:
            out = values.reshape(shape, order="F")
        else:
            out = np.zeros(shape)
            out[rows, cols] = values
        return out.ravel() if shape[1] == 1 else out


class VMFunction(_Ports):
    """The same interface over a CasADi Function (the fallback without a compiler)."""

    def __init__(self, fn: ca.Function):
        self.name = fn.name()
        self.in_names, self.out_names = _port_names(fn)
        self._fn = fn
        self.in_shapes = [fn.sparsity_in(i).shape for i in range(fn.n_in())]

    def call(self, args) -> list[np.ndarray]:
        """The outputs for the inputs ``args`` in port order."""
        outs = self._fn.call([np.asarray(a, dtype=float) for a in args])
        return [np.array(o).ravel() if o.shape[1] == 1 else np.array(o) for o in outs]


def chunked_call(gen: GeneratedModel, name: str, columns: dict, shared: dict, reduce: bool, *,
                 neutral: dict | None = None) -> dict[str, np.ndarray]:
    """Evaluate ``<name>_sum`` (``reduce``: summed) or ``<name>_map`` (concatenated) over the
    columns in chunks of compiled code; inputs and outputs by port name.

    ``columns``: the per-sample inputs (one column each), ``shared``: the inputs every sample
    shares. A short last chunk is padded and cut back: with copies of its last column, or for
    sums with ``neutral`` columns that contribute nothing (else the remainder goes through the
    per-sample Function mapped by CasADi, which converts every value to a DM — slow).
    """
    chunk_fn = gen.fast(f"{name}_sum" if reduce else f"{name}_map")
    chunk = int(chunk_fn.in_shapes[0][1])
    total = next(iter(columns.values())).shape[1]
    full = total // chunk * chunk

    def call(cols):
        return chunk_fn(**cols, **shared)

    pieces = [call({k: c[:, start:start + chunk] for k, c in columns.items()})
              for start in range(0, full, chunk)]
    rest = total - full
    if rest and reduce and neutral is None:
        base = getattr(gen, name)
        outs = base.map(rest).call({**{k: c[:, full:] for k, c in columns.items()}, **shared})
        # Each output is horizontally stacked: rows × (m · cols); sum its m blocks.
        sums = {k: np.array(outs[k]).reshape(base.size1_out(k), rest,
                                             base.size2_out(k)).sum(axis=1)
                for k in base.name_out()}
        pieces.append({k: a.ravel() if a.shape[1] == 1 else a for k, a in sums.items()})
    elif rest:
        def padded(k, c):
            fill = (np.asarray(neutral[k], float).reshape(-1, 1) if reduce else c[:, -1:])
            return np.hstack([c[:, full:], np.repeat(fill, chunk - rest, axis=1)])

        out = call({k: padded(k, c) for k, c in columns.items()})
        pieces.append(out if reduce else {k: p[..., :rest] for k, p in out.items()})
    if reduce:
        return {k: sum(p[k] for p in pieces) for k in pieces[0]}
    return {k: np.hstack([p[k] for p in pieces]) for k in pieces[0]}
