"""runtime/c/force_imm.c from Python: the two-mode filter's C handle over the compiled step, its
halves and the noise of a change of σ_f (:mod:`runtime.force.imm` says what it computes), and
the library it is built into. Numerics only."""

from __future__ import annotations

import numpy as np

from itogen.runtime.force.ekf import state_size

#: The step's ports that runtime/c/force_imm.c addresses, in its order (force_imm.h).
IMM_INPUTS = ("z", "tau", "x_hat", "P", "sigma_f")
IMM_OUTPUTS = ("x_post", "P_post", "x_next", "P_next", "Phi", "nu", "S")
#: The ports of the step's halves that it addresses (inputs, outputs), in its order.
UPDATE_PORTS = (("z", "x_hat", "P"), ("x_post", "P_post", "nu", "S"))
PREDICT_PORTS = (("x_post", "tau", "sigma_f"), ("x_next", "Phi", "Q"))
NOISE_PORTS = (("Phi", "variance"), ("Q_delta",))


def imm_library():
    """runtime/c/force_imm.c's library, typed (None where no compiler is found)."""
    import ctypes

    from itogen.runtime.core.compile import LoadError, compile_helper

    try:
        lib = ctypes.CDLL(str(compile_helper("force_imm")))
    except (LoadError, OSError):
        return None
    return typed(lib)


def typed(lib):
    """``lib``'s force_imm.c functions typed (its own library, or the stream's)."""
    import ctypes

    p = ctypes.c_void_p
    lib.itogen_imm_new.restype = p
    lib.itogen_imm_halves.restype = ctypes.c_int
    lib.itogen_imm_mode_noise.restype = ctypes.c_int
    lib.itogen_imm_run.restype = ctypes.c_int
    lib.itogen_imm_free.restype = None
    lib.itogen_imm_free.argtypes = [p]
    return lib


def fixed_inputs(fn, shared: dict, keep: list):
    """The pointers to the compiled ``fn``'s inputs that every sample shares (the others
    NULL), ``sz_arg`` of them as the C side copies them; the arrays go into ``keep``."""
    arrays = [np.asfortranarray(np.asarray(shared[k], float)) if k in shared else None
              for k in fn.in_names]
    keep.append(arrays)
    return _pointers(arrays + [None] * (fn.work_sizes[0] - len(arrays)))


def _ports(fn, inputs, outputs, size: int):
    import ctypes

    return (ctypes.c_int * size)(*[fn.in_names.index(k) for k in inputs],
                                 *[fn.out_names.index(k) for k in outputs])


def new_filter(lib, step, shared: dict, sigmas, p, c0, keep: list):
    """runtime/c/force_imm.c's filter (its handle) over the compiled ``step``: each mode's σ_f
    ``sigmas``, the transitions ``p`` (p[i, j], i to j) and the start ``c0``; the arrays it
    points to go into ``keep``, which must outlive it. MemoryError where it runs out."""
    import ctypes

    n = int(dict(zip(step.in_names, step.in_shapes))["z"][0])
    sparse = [step.out_nonzeros[step.out_names.index(k)] for k in IMM_OUTPUTS]
    nonzeros = [None if s is None else np.asarray(s, np.int64) for s in sparse]
    arrays = [np.ascontiguousarray(a, float) for a in (*sigmas, np.asarray(p).T.ravel(), c0)]
    keep += [nonzeros, arrays]
    counts = (ctypes.c_longlong * 7)(*[0 if s is None else len(s) for s in sparse])
    imm = lib.itogen_imm_new(
        n, state_size(step), ctypes.c_void_p(step.address),
        _ports(step, IMM_INPUTS, IMM_OUTPUTS, 12), _pointers(nonzeros), counts,
        *(ctypes.c_longlong(v) for v in step.work_sizes), fixed_inputs(step, shared, keep),
        _pointers(arrays[:2]), ctypes.c_void_p(arrays[2].ctypes.data),
        ctypes.c_void_p(arrays[3].ctypes.data))
    if not imm:
        raise MemoryError("itogen_imm_new: out of memory")
    return imm


def set_halves(lib, imm, halves, shared: dict, keep: list) -> None:
    """The filter ``imm`` (runtime/c/force_imm.c's) calls ``halves``, the step's update and
    prediction generated apart (``force_observer_update``, ``force_observer_predict``), in
    place of the step, and the noise of a change of σ_f (``force_observer_mode_noise``) in
    place of the contact mode's prediction, where ``halves`` holds it."""
    import ctypes

    update, predict = halves[:2]
    sizes = [(ctypes.c_longlong * 4)(*fn.work_sizes) for fn in halves]
    if lib.itogen_imm_halves(
            ctypes.c_void_p(imm), ctypes.c_void_p(update.address),
            _ports(update, UPDATE_PORTS[0], UPDATE_PORTS[1], 7), sizes[0],
            fixed_inputs(update, shared, keep), ctypes.c_void_p(predict.address),
            _ports(predict, PREDICT_PORTS[0], PREDICT_PORTS[1], 6), sizes[1],
            fixed_inputs(predict, shared, keep)):
        raise MemoryError("itogen_imm_halves: out of memory")
    if len(halves) > 2:
        noise = halves[2]
        if lib.itogen_imm_mode_noise(
                ctypes.c_void_p(imm), ctypes.c_void_p(noise.address),
                _ports(noise, NOISE_PORTS[0], NOISE_PORTS[1], 3), sizes[2],
                fixed_inputs(noise, shared, keep)):
            raise MemoryError("itogen_imm_mode_noise: out of memory")


#: The generated functions the two-mode filter calls in place of the step, where the model has
#: them: the update, the prediction, and (optional) the noise of a change of σ_f.
HALVES = ("force_observer_update", "force_observer_predict", "force_observer_mode_noise")


def step_halves(gen, fresh: bool = False):
    """The generated model's :data:`HALVES` (the last where it has it), the step's halves
    (None where it has none, or they are not compiled)."""
    names = [name for name in HALVES if name in gen.manifest["functions"]]
    if names[:2] != list(HALVES[:2]):
        return None
    halves = tuple(gen.fast(name, fresh=fresh) for name in names)
    return halves if all(hasattr(fn, "address") for fn in halves) else None


def _pointers(arrays):
    import ctypes

    return (ctypes.c_void_p * max(len(arrays), 1))(*[
        None if a is None else a.ctypes.data for a in arrays])
