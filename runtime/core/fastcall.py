"""Call compiled generated functions on numpy arrays without copying through CasADi's DM.

CasADi's Python layer converts every numpy input to a DM element by element (≈ 50 ns a
double), which dominates a chunk of 10⁴ samples, and a ctypes call costs ~3 µs before the C
runs. The generated C has a plain calling convention — ``int f(const double** arg,
double** res, long long* iw, double* w, int mem)`` — so a small extension
(``runtime/c/pycall.c``, built into the cache on first use) hands it the numpy buffers
directly: one call, or a batch of N states looped in C. Where the extension cannot be built
(no ``Python.h``) the same calls go through ctypes, slower. Each :class:`FastFunction` owns
its work arrays: use one per thread.
"""

from __future__ import annotations

import ctypes
import importlib.util
from functools import cache
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from itogen.runtime.core.compile import EXTENSION, LoadError, compile_extension
from itogen.runtime.core.ctypes_kernel import CtypesKernel

if TYPE_CHECKING:   # only for the annotation: a GeneratedModel is passed in
    from itogen.runtime.core.loader import GeneratedModel

_INT = ctypes.c_longlong  # casadi_int of the generated code ("long long int")
#: What a buffer the extension cannot take raises (wrong layout, type or size).
_REFUSED = (TypeError, ValueError, BufferError)


# The caches below hold process-wide handles, not results: the dynamic loader maps a library
# once per process whatever Python does (dlopen of the same path gives the same handle, and ctypes
# never closes it), and every kernel keeps raw pointers into it. Each cache keeps the one Python
# object over such a handle; no caller could own a second one.
@cache
def _library(path: str) -> ctypes.CDLL:
    return ctypes.CDLL(path)


@cache
def extension():
    """The compiled call extension's module, or None where it cannot be built: one per process,
    since its file is mapped once (a second load would be a second module object over the same
    C code and statics). The file depends only on its source, the compiler, Python and numpy,
    not on which cache folder holds it."""
    try:
        path = compile_extension()
    except LoadError:
        return None
    spec = importlib.util.spec_from_file_location(EXTENSION, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class _Ports:
    """Calling by port name, as CasADi does: inputs by position give the outputs as a list,
    inputs by name (every one, ``f(x=…, theta=…)``) give them as a dict by output name.
    ``out=``: a list of arrays (one per output, in its dense shape; None: not computed) that
    the outputs are written into and returned."""

    name: str
    in_names: tuple[str, ...]
    out_names: tuple[str, ...]

    def __call__(self, *args, out=None, **kwargs):
        if not kwargs:
            return self.call(args, out=out)
        return dict(zip(self.out_names, self.call(self._by_name(args, kwargs), out=out)))

    def batch(self, *args, out=None, **kwargs):
        """Many states in one call: each input either one state's value (shared) or an array
        of N of them along a new first axis (N × dim for a vector port, N for a scalar,
        N × rows × cols for a matrix; C- or Fortran-ordered); the outputs likewise, N along
        their first axis. Looped in C (compiled) or by a CasADi map."""
        if not kwargs:
            return self.call_batch(args, out=out)
        return dict(zip(self.out_names, self.call_batch(self._by_name(args, kwargs), out=out)))

    def _by_name(self, args, kwargs):
        if args:
            raise TypeError(f"{self.name}: give its inputs by position or by name, not both")
        unknown = sorted(set(kwargs) - set(self.in_names))
        missing = [k for k in self.in_names if k not in kwargs]
        if unknown or missing:
            raise TypeError(f"{self.name} takes {', '.join(self.in_names)}"
                            + (f"; unknown: {', '.join(unknown)}" if unknown else "")
                            + (f"; missing: {', '.join(missing)}" if missing else ""))
        return tuple(kwargs[k] for k in self.in_names)

    def _check_count(self, args):
        if len(args) != len(self.in_shapes):
            raise TypeError(f"{self.name} takes {len(self.in_shapes)} inputs, got {len(args)}")

    def batched(self, args) -> list[bool]:
        """Which of a batch's inputs hold N states (one axis more than their port)."""
        return [np.ndim(a) == _port_ndim(shape) + 1 for a, shape in zip(args, self.in_shapes)]

    def batch_count(self, args) -> int:
        """N of a batch: the length of the inputs given one axis more than their port."""
        self._check_count(args)
        counts = {np.shape(a)[0] for a, batched in zip(args, self.batched(args)) if batched}
        if len(counts) != 1:
            raise ValueError(f"{self.name}.batch: " + (
                "no input has a leading axis of states" if not counts else
                f"the inputs' leading axes differ ({', '.join(map(str, sorted(counts)))})"))
        return counts.pop()


def _port_ndim(shape) -> int:
    """A port's natural number of axes: 0 for a scalar, 1 for a column vector, else 2."""
    return 0 if shape == (1, 1) else 1 if shape[1] == 1 else 2


def _port_names(fn: ca.Function) -> tuple[tuple[str, ...], tuple[str, ...]]:
    return tuple(fn.name_in()), tuple(fn.name_out())


class FastFunction(_Ports):
    """A compiled generated function called on numpy arrays; returns dense float arrays.

    Inputs must have the Function's dense shape (a vector may be given 1-D, a scalar as a
    float), by position or by port name (:class:`_Ports`). Outputs come back dense, in the
    Function's shapes, with vectors flattened to 1-D; ``out=`` writes them into the arrays
    given instead (matrices Fortran-ordered). :meth:`batch` evaluates N states in one call.
    ``fn`` is the compiled Function (``casadi.external``: its name is the C symbol); ``name``
    the function's name in messages (default: the symbol).

    Where the call extension builds, an instance is also its ``Kernel``, whose C ``__call__``
    takes the common call (inputs by position, new outputs) without running Python; the rest
    comes back to :meth:`_slow_call`. ``use_extension=False``: ctypes (for comparison).
    """

    def __new__(cls, library, fn, *, name: str | None = None, use_extension: bool = True):
        ext = extension() if use_extension else None
        if ext is None or cls is not FastFunction:
            return super().__new__(cls)
        kind = _extension_class(ext)
        return ext.Kernel.__new__(kind)

    def __init__(self, library: str, fn: ca.Function, *, name: str | None = None,
                 use_extension: bool = True):
        self.name = name or fn.name()           # the function's; fn.name() is its C symbol
        self.in_names, self.out_names = _port_names(fn)
        lib = _library(str(library))
        symbol = getattr(lib, fn.name())
        sizes = [_INT() for _ in range(4)]
        getattr(lib, f"{fn.name()}_work")(*[ctypes.byref(s) for s in sizes])
        self.in_shapes = [fn.sparsity_in(i).shape for i in range(fn.n_in())]
        for i, sp in enumerate(fn.sparsity_in(i) for i in range(fn.n_in())):
            if sp.nnz() != sp.numel():
                raise ValueError(f"{self.name}: input {fn.name_in(i)} is sparse; "
                                 "call the CasADi Function instead")
        self.out_shapes = [fn.sparsity_out(i).shape for i in range(fn.n_out())]
        outputs = []
        for i, (rows, cols) in enumerate(self.out_shapes):
            sp = fn.sparsity_out(i)
            r, c = sp.get_triplet()
            outputs.append((rows, cols, None if sp.nnz() == sp.numel() else tuple(
                int(k) for k in np.asarray(c) * rows + np.asarray(r))))
        spec = (ctypes.cast(symbol, ctypes.c_void_p).value,
                tuple(r * c for r, c in self.in_shapes), tuple(outputs),
                *(s.value for s in sizes))
        # for C that calls the function itself (runtime/c/force_stream.c): its address, its
        # work sizes sz_arg, sz_res, sz_iw, sz_w, and where each output is stored sparse, the
        # dense column-major positions of its nonzeros (None: dense)
        self.address, self.work_sizes = spec[0], tuple(s.value for s in sizes)
        self.out_nonzeros = tuple(o[2] for o in outputs)
        if isinstance(self, _Kernel):
            extension().Kernel.__init__(self, *spec)
            self.backend, self._kernel = "extension", self
        else:
            self.backend, self._kernel = "ctypes", CtypesKernel(*spec)
        # What a call allocates: each output's dense shape (vectors 1-D).
        self._fresh = [(r,) if c == 1 else (r, c) for r, c in self.out_shapes]

    def _slow_call(self, *args, out=None, **kwargs):
        """What the extension's C ``__call__`` hands back: by name, ``out=``, a conversion."""
        return _Ports.__call__(self, *args, out=out, **kwargs)

    def call(self, args, *, out=None) -> list[np.ndarray]:
        """The outputs for the inputs ``args`` in port order (written into ``out``'s arrays
        where given, else into new ones)."""
        outs = [np.empty(shape, None, "F") for shape in self._fresh] if out is None else (
            self._given(out))
        args = args if type(args) is tuple else tuple(args)
        try:
            status = self._kernel.call_into(args, outs)
        except _REFUSED:
            converted = tuple(self._converted(args))
            status = self._checked(lambda: self._kernel.call_into(converted, outs))
        if status != 0:
            raise RuntimeError(f"{self.name} returned {status}")
        return outs

    def batch_outputs(self, count: int) -> list[np.ndarray]:
        """New arrays for a batch's outputs, each in the layout the C writes (a matrix output's
        state-major transpose), so that a run of states (``o[a:b]``) is written in place."""
        return [np.empty(s) if len(s) < 3 else np.empty(s).swapaxes(1, 2)
                for s in (_batch_shape(shape, count) for shape in self.out_shapes)]

    def call_batch(self, args, *, out=None) -> list[np.ndarray]:
        """:meth:`batch` by position."""
        count = self.batch_count(args)
        inputs = tuple(_batch_input(a, shape, count) for a, shape in zip(args, self.in_shapes))
        shapes = [_batch_shape(shape, count) for shape in self.out_shapes]
        given = None if out is None else self._given(out)
        for j, (o, s) in enumerate(zip(given or (), shapes)):
            want = s if len(s) < 3 else (count, s[2], s[1])
            if o is not None and np.shape(o) != want:
                raise ValueError(f"{self.name}: output {j} of the batch has shape "
                                 f"{np.shape(o)}, expected {want}")
        # The buffers the C writes: an out= array where its layout is the C's, else new.
        buffers = [np.empty(s) for s in shapes] if given is None else [
            None if o is None else _state_major(o, s) for o, s in zip(given, shapes)]
        status, failed_at = self._checked(lambda: self._kernel.batch_into(count, inputs,
                                                                          buffers))
        if status != 0:
            raise RuntimeError(f"{self.name} returned {status} at state {failed_at}")
        results = [None if b is None else (np.swapaxes(b, 1, 2) if b.ndim == 3 else b)
                   for b in buffers]
        return results if given is None else _into(results, given)

    def _given(self, out):
        if len(out) != len(self.out_shapes):
            raise TypeError(f"{self.name} has {len(self.out_shapes)} outputs, out= gives "
                            f"{len(out)}")
        return out if type(out) is list else list(out)

    def _checked(self, run):
        try:
            return run()
        except _REFUSED as exc:
            raise ValueError(f"{self.name}: {exc}") from None

    def _converted(self, args):
        self._check_count(args)
        converted = []
        for i, (a, shape) in enumerate(zip(args, self.in_shapes)):
            a = np.asarray(a, dtype=float)
            if a.size != shape[0] * shape[1]:
                raise ValueError(f"{self.name}: input {i} has {a.size} values, expected "
                                 f"{shape[0]} × {shape[1]}")
            converted.append(np.asfortranarray(a.reshape(shape, order="F")))
        return converted


class _Kernel:
    """Marks the FastFunction classes whose instances are the extension's Kernel."""


@cache
def _extension_class(ext) -> type:
    """FastFunction over the extension's Kernel: the Kernel first, so that its C
    ``__call__`` is the instance's; FastFunction's ``__init__``. One class per extension
    module (kept, as the module is), so that every FastFunction over it is of one type."""
    return type("FastFunction", (ext.Kernel, FastFunction, _Kernel),
                {"__module__": __name__, "__init__": FastFunction.__init__})


def _batch_input(a, shape, count):
    """One batch input as the C loop reads it: a state's values together (column-major
    within a matrix), N states one after another; or a shared one's values."""
    if np.ndim(a) == _port_ndim(shape) + 1:
        a = np.asarray(a, dtype=float)
        if a.ndim == 3:
            a = np.swapaxes(a, 1, 2)          # each state's matrix column-major
        return np.ascontiguousarray(a.reshape(count, -1) if a.ndim < 3 else a)
    if isinstance(a, float):
        return a
    return np.ascontiguousarray(np.asarray(a, dtype=float).reshape(-1, order="F"))


def _batch_shape(shape, count):
    """The buffer a batch output is written into: N × rows for a vector, N for a scalar,
    N × cols × rows for a matrix (each state's matrix column-major, returned swapped)."""
    return {0: (count,), 1: (count, shape[0])}.get(_port_ndim(shape),
                                                     (count, shape[1], shape[0]))


def _state_major(o, shape):
    """The buffer the C writes a batch ``out=`` array through: the array itself (or, for a
    matrix, its transposed view) where that has the C's layout, else a new one that
    :func:`_into` copies into it."""
    view = np.swapaxes(o, 1, 2) if o.ndim == 3 else o
    if (view.shape == tuple(shape) and view.dtype == np.float64 and view.flags.c_contiguous
            and view.flags.writeable):
        return view
    return np.empty(shape)


class VMFunction(_Ports):
    """The same interface over a CasADi Function (the fallback without a compiler)."""

    def __init__(self, fn: ca.Function):
        self.name = fn.name()
        self.in_names, self.out_names = _port_names(fn)
        self._fn = fn
        self.in_shapes = [fn.sparsity_in(i).shape for i in range(fn.n_in())]

    def call(self, args, *, out=None) -> list[np.ndarray]:
        """The outputs for the inputs ``args`` in port order."""
        self._check_count(args)
        outs = self._fn.call([np.asarray(a, dtype=float) for a in args])
        return _into([np.array(o).ravel() if o.shape[1] == 1 else np.array(o) for o in outs],
                     out)

    def call_batch(self, args, *, out=None) -> list[np.ndarray]:
        """:meth:`batch` by position: a CasADi map over the states."""
        count = self.batch_count(args)
        columns = []
        for a, shape in zip(args, self.in_shapes):
            if np.ndim(a) != _port_ndim(shape) + 1:
                columns.append(np.asarray(a, dtype=float))
                continue
            a = np.asarray(a, dtype=float).reshape(count, shape[0], shape[1])
            columns.append(np.hstack(list(a)))             # rows × (cols · N)
        outs = self._fn.map(count).call(columns)
        results = []
        for i, o in enumerate(outs):
            r, c = self._fn.size1_out(i), self._fn.size2_out(i)
            per = np.array(o).reshape(r, count, c).transpose(1, 0, 2)
            results.append(per[:, 0, 0] if (r, c) == (1, 1) else per[:, :, 0] if c == 1
                           else per)
        return _into(results, out)


def _into(results, out):
    """``out``'s arrays holding ``results`` (copied unless they are the same memory)."""
    if out is None:
        return results
    for o, r in zip(out, results):
        if o is not None and not np.may_share_memory(o, r):
            o[...] = r
    return list(out)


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
