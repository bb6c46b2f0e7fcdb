"""The force observer's whole online sample timed and counted for a URDF robot's row: the
stream of runtime/c/force_stream.c (the generated EKF step and a 20-sample lag's recursion) in
a C loop (runtime/c/stream_count.c), built as ``itogen c-example --force``'s Makefile builds
it (-O3, -march=native -ffp-contract=fast where the compiler takes them), its machine
instructions a sample (valgrind, of a build for :data:`COUNT_ARCH`), the same with two modes,
and the Python observer's rate through it."""

from __future__ import annotations

import platform
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from itogen.runtime.bench.c_calls import _callgrind_total
from itogen.runtime.core.compile import compiler
from itogen.runtime.force.imm import Modes

SOURCES = Path(__file__).resolve().parents[1] / "c"
#: The lag [samples] the figures are for: the default 20 ms at 1 kHz.
LAG = 20

#: Two modes of the order the xArm7's records gave (the timing does not depend on them).
BENCH_MODES = Modes(free_scale=0.06, contact_scale=11.0, free_dwell_s=0.2,
                    contact_dwell_s=0.01)


#: The instruction set the instructions are counted for on x86-64 (AVX2 and FMA): a count
#: that does not depend on the machine's own vector units, and one valgrind runs (it stops
#: at AVX-512's instructions, which -march=native emits where the CPU has them).
COUNT_ARCH = "x86-64-v3"


def _count_flags(cc: str, native: list[str]) -> list[str]:
    """The flags of the build whose instructions are counted: ``native``'s with -march=
    :data:`COUNT_ARCH` on an x86-64 machine whose compiler takes it, else ``native``."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return native
    from itogen.runtime.force.c_example import takes

    flags = [f"-march={COUNT_ARCH}", "-ffp-contract=fast"]
    return flags if takes(cc, flags) else native


def _stream_c(gen, folder: Path, settings: dict, samples: int, repeats: int, key: str) -> dict:
    """``{key}_ns`` and ``{key}_machine_instructions`` of the stream at ``settings``, built
    as its Makefile builds it (None where no compiler or valgrind is found)."""
    from itogen.runtime.force.c_example import CFLAGS, fast_flags, group_file, levels_header

    out = dict.fromkeys((f"{key}_ns", f"{key}_machine_instructions"))
    cc = compiler()
    if cc is None:
        return out
    with tempfile.TemporaryDirectory(prefix="itogen-stream-") as tmp:
        tmp = Path(tmp)
        (tmp / "force_levels.h").write_text(levels_header(gen, settings, source="the bench"))
        for name in ("force_stream.c", "force_stream.h", "force_imm.c", "force_imm.h",
                     "stream_count.c"):
            shutil.copyfile(SOURCES / name, tmp / name)
        for header in {group_file(gen)[:-2] + ".h", "kernels.h"}:
            if (folder / header).is_file():
                shutil.copyfile(folder / header, tmp / header)
        exe = tmp / "stream_count"
        sources = [folder / group_file(gen)] + (
            [folder / "kernels.c"] if (folder / "kernels.c").is_file() else [])
        native = fast_flags(cc)                                        # as its Makefile
        files = [*(str(tmp / f) for f in ("stream_count.c", "force_stream.c", "force_imm.c")),
                 *map(str, sources), "-lm"]
        subprocess.run([cc, *CFLAGS.split(), *native, "-o", str(exe), *files], check=True,
                       capture_output=True)
        out[f"{key}_ns"] = statistics.median(float(subprocess.run(
            [str(exe), str(samples)], capture_output=True, text=True, check=True).stdout)
            for _ in range(repeats))
        if shutil.which("valgrind"):
            counted = tmp / "stream_count_counted"
            subprocess.run([cc, *CFLAGS.split(), *_count_flags(cc, native), "-o", str(counted),
                            *files], check=True, capture_output=True)
            counts = [_callgrind_total([str(counted), str(k)], tmp / f"{k}.out")
                      for k in (200, 400)]
            if None not in counts:
                out[f"{key}_machine_instructions"] = (counts[1] - counts[0]) / 200
    return out


def bench_settings(n: int, lag: int = LAG) -> dict:
    """Levels of the order a 7-joint arm's record gives (the timing does not depend on them)."""
    from itogen.runtime.force.ekf import NoiseLevels

    return {"dt": 1e-3, "levels": NoiseLevels(sigma_q=1e-5, sigma_w=1e-3, sigma_f=1.0),
            "lag": lag, "floor": np.zeros(n), "alpha": 1e-3, "coulomb": None}


def _python_khz(obs, n: int, samples: int, repeats: int) -> float:
    """The median rate [kHz] of ``obs.step`` over ``samples`` synthetic samples."""
    rates = []
    for _ in range(repeats):
        begin = time.perf_counter()
        for k in range(samples):
            obs.step(k * 1e-3, 0.3 + 0.2 * np.sin(1e-3 * k * np.arange(1, n + 1)), np.zeros(n))
        obs.finish()
        rates.append(samples / (time.perf_counter() - begin) / 1e3)
    return statistics.median(rates)


def force_stream_figures(folder: Path, *, samples: int, repeats: int) -> dict:
    """``force_stream_ns`` (median over ``repeats`` of ``samples``), ``force_stream_machine_
    instructions`` (a sample's, valgrind), the same of two modes (``force_stream_imm_…``:
    :data:`BENCH_MODES`), and ``force_observer_python_khz`` and ``force_observer_imm_python_
    khz`` (the Python observer of one and of two modes, as ``itogen.force_observer`` builds
    them: engine c where a compiler is found, two modes over the step's halves) of the
    generated model ``folder``; None where no compiler or valgrind is found."""
    from itogen.runtime.core.loader import load
    from itogen.runtime.force.imm_c import step_halves
    from itogen.runtime.force.streaming import ForceObserver

    gen = load(str(folder))
    settings = bench_settings(gen.n)
    out = {**_stream_c(gen, folder, settings, samples, repeats, "force_stream"),
           **_stream_c(gen, folder, {**settings, "modes": BENCH_MODES}, samples, repeats,
                       "force_stream_imm")}
    obs = ForceObserver(gen.fast("force_observer_step"), n=gen.n, theta=gen.theta_nominal,
                        **settings)
    out["force_observer_python_khz"] = _python_khz(obs, gen.n, samples, repeats)
    out["force_observer_python_engine"] = obs.engine
    obs = ForceObserver(gen.fast("force_observer_step"), n=gen.n, theta=gen.theta_nominal,
                        modes=BENCH_MODES, halves=step_halves(gen, fresh=True), **settings)
    out["force_observer_imm_python_khz"] = _python_khz(obs, gen.n, samples, repeats)
    return out
