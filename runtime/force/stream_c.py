"""The force observer's C engine: runtime/c/force_stream.c (with runtime/c/force_imm.c for two
modes), which calls the compiled step itself, one ctypes call a sample, and returns the estimate
with its σ and χ² (:class:`~runtime.force.streaming.ForceObserver` chooses it)."""

from __future__ import annotations

import numpy as np

from itogen.runtime.force.ekf import NoiseLevels

#: The step's ports that runtime/c/force_stream.c addresses, in its order (force_stream.h).
STREAM_INPUTS = ("z", "tau", "x_hat", "P")
STREAM_OUTPUTS = ("x_post", "P_post", "x_next", "P_next", "Phi", "nu", "S", "skipped")


def mode_arrays(shared: dict, levels: NoiseLevels, n: int, modes, dt: float) -> list:
    """The two-mode stream's arrays (itogen_force_stream_modes): the step's σ_f in the free
    and the contact mode, the transition matrix (column-major) and the first sample's mode
    probabilities."""
    from itogen.runtime.force.imm import mode_intensities

    free, contact = mode_intensities(shared, levels, n, modes)
    return [np.ascontiguousarray(a, float) for a in (
        free, contact, modes.transitions(dt).ravel(order="F"), modes.stationary())]


class CEngine:
    """A sample's work in C: runtime/c/force_stream.c, which calls the compiled step itself
    (one ctypes call a sample) and returns the estimate with its σ and χ²; with ``modes``
    (and the time step ``dt``), the two-mode filter, over the step's ``halves`` where given
    (:func:`~runtime.force.imm.step_halves`)."""

    def __init__(self, step, shared: dict, n: int, levels: NoiseLevels, lag: int, floor,
                 threshold: float, dead_zone=None, scale=None, modes=None, dt=None,
                 halves=None):
        import ctypes
        import weakref

        from itogen.runtime.core.compile import compile_helper
        from itogen.runtime.force.imm_c import fixed_inputs

        lib = _stream_library(str(compile_helper("force_stream", also=("force_imm",))))
        sz_arg, sz_res, sz_iw, sz_w = step.work_sizes
        self._keep: list = []             # what the step's shared inputs point to
        fixed = fixed_inputs(step, shared, self._keep)
        ports = (ctypes.c_int * 12)(*[step.in_names.index(k) for k in STREAM_INPUTS],
                                    *[step.out_names.index(k) for k in STREAM_OUTPUTS])
        self._floor = np.asarray(floor, float).copy()
        handle = lib.itogen_force_stream_new(
            n, lag, ctypes.c_void_p(step.address), ports, sz_arg, sz_res, sz_iw, sz_w, fixed,
            self._floor.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), threshold,
            levels.sigma_q, levels.sigma_f0)
        if not handle:
            raise MemoryError("itogen_force_stream_new: out of memory")
        self._dead, self._scale = (None if v is None else np.ascontiguousarray(v, float)
                                   for v in (dead_zone, scale))
        for setter, values in ((lib.itogen_force_stream_dead_zone, self._dead),
                               (lib.itogen_force_stream_band_scale, self._scale)):
            if values is not None:
                setter(ctypes.c_void_p(handle), values.ctypes.data_as(
                    ctypes.POINTER(ctypes.c_double)))
        self._finalizer = weakref.finalize(self, lib.itogen_force_stream_free, handle)
        if modes is not None:             # two modes: each one's σ_f, the switching
            self._modes = mode_arrays(shared, levels, n, modes, dt)
            if lib.itogen_force_stream_modes(
                    ctypes.c_void_p(handle), step.in_names.index("sigma_f"),
                    *(ctypes.c_void_p(a.ctypes.data) for a in self._modes)):
                raise MemoryError("itogen_force_stream_modes: out of memory")
            if halves is not None:        # the step's update and prediction apart
                from itogen.runtime.force.imm_c import set_halves, typed

                typed(lib)
                imm = lib.itogen_force_stream_imm(ctypes.c_void_p(handle))
                set_halves(lib, imm, halves, shared, self._keep)
        self._lib, self._handle, self.n = lib, handle, n
        self._z, self._tau, self._est, self._sig = (np.empty(n) for _ in range(4))
        self._sample, self._chi2, self._contact = (ctypes.c_longlong(), ctypes.c_double(),
                                                   ctypes.c_int())
        pointer = ctypes.POINTER(ctypes.c_double)
        self._args = (ctypes.c_void_p(handle), self._z.ctypes.data_as(pointer),
                      self._tau.ctypes.data_as(pointer), ctypes.byref(self._sample),
                      self._est.ctypes.data_as(pointer), self._sig.ctypes.data_as(pointer),
                      ctypes.byref(self._chi2), ctypes.byref(self._contact))

    def reset(self) -> None:
        self._lib.itogen_force_stream_reset(self._args[0])

    def step(self, q, tau):
        self._z[:], self._tau[:] = q, tau
        status = self._lib.itogen_force_stream_step(*self._args)
        if status < 0:
            raise RuntimeError(f"force_observer_step returned {-status}")
        return self._found() if status else None

    def drain(self) -> list:
        held = []
        while self._lib.itogen_force_stream_drain(self._args[0], *self._args[3:]):
            held.append(self._found())
        return held

    def _found(self):
        return (self._sample.value, self._est.copy(), self._sig.copy(), self._chi2.value,
                bool(self._contact.value))


def _stream_library(path: str):
    """runtime/c/force_stream.c's library, its functions typed."""
    import ctypes

    lib = ctypes.CDLL(path)
    p, i, ll, d = ctypes.c_void_p, ctypes.c_int, ctypes.c_longlong, ctypes.c_double
    lib.itogen_force_stream_new.restype = p
    lib.itogen_force_stream_new.argtypes = [i, i, p, ctypes.POINTER(i), ll, ll, ll, ll,
                                            ctypes.POINTER(p), ctypes.POINTER(d), d, d, d]
    lib.itogen_force_stream_step.restype = i
    lib.itogen_force_stream_drain.restype = i
    lib.itogen_force_stream_reset.restype = None
    lib.itogen_force_stream_dead_zone.restype = None
    lib.itogen_force_stream_band_scale.restype = None
    lib.itogen_force_stream_modes.restype = i
    lib.itogen_force_stream_modes.argtypes = [p, i, p, p, p, p]
    lib.itogen_force_stream_imm.restype = p
    lib.itogen_force_stream_imm.argtypes = [p]
    lib.itogen_force_stream_free.restype = None
    lib.itogen_force_stream_free.argtypes = [p]
    return lib


