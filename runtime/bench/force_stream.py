"""The force observer's whole online sample timed and counted for a URDF robot's row: the
stream of runtime/c/force_stream.c (the generated EKF step and a 20-sample lag's recursion) in
a C loop (runtime/c/stream_count.c), built as ``itogen c-example --force``'s Makefile builds
it (-O3, -march=native where the compiler takes it), its machine instructions a sample
(valgrind), and the Python observer's rate through it."""

from __future__ import annotations

import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from itogen.runtime.bench.c_calls import _callgrind_total
from itogen.runtime.core.compile import NATIVE, Toolchain, compiler

SOURCES = Path(__file__).resolve().parents[1] / "c"
#: The lag [samples] the figures are for: the default 20 ms at 1 kHz.
LAG = 20


def bench_settings(n: int, lag: int = LAG) -> dict:
    """Levels of the order a 7-joint arm's record gives (the timing does not depend on them)."""
    from itogen.runtime.force.ekf import NoiseLevels

    return {"dt": 1e-3, "levels": NoiseLevels(sigma_q=1e-5, sigma_w=1e-3, sigma_f=1.0),
            "lag": lag, "floor": np.zeros(n), "alpha": 1e-3, "coulomb": None}


def force_stream_figures(folder: Path, *, samples: int, repeats: int) -> dict:
    """``force_stream_ns`` (median over ``repeats`` of ``samples``), ``force_stream_machine_
    instructions`` (a sample's, valgrind) and ``force_observer_python_khz`` (the Python
    observer, engine c) of the generated model ``folder``; None where no compiler or valgrind
    is found."""
    from itogen.runtime.core.loader import load
    from itogen.runtime.force.c_example import CFLAGS, group_file, levels_header
    from itogen.runtime.force.streaming import ForceObserver

    gen, out = load(str(folder)), dict.fromkeys(
        ("force_stream_ns", "force_stream_machine_instructions", "force_observer_python_khz"))
    settings = bench_settings(gen.n)
    cc = compiler()
    if cc is not None:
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
            native = [NATIVE] if Toolchain.find().takes(NATIVE) else []   # as its Makefile
            subprocess.run([cc, *CFLAGS.split(), *native, "-o", str(exe),
                            str(tmp / "stream_count.c"),
                            str(tmp / "force_stream.c"), str(tmp / "force_imm.c"),
                            *map(str, sources), "-lm"],
                           check=True, capture_output=True)
            out["force_stream_ns"] = statistics.median(float(subprocess.run(
                [str(exe), str(samples)], capture_output=True, text=True, check=True).stdout)
                for _ in range(repeats))
            if shutil.which("valgrind"):
                counts = [_callgrind_total([str(exe), str(k)], tmp / f"{k}.out")
                          for k in (200, 400)]
                if None not in counts:
                    out["force_stream_machine_instructions"] = (counts[1] - counts[0]) / 200
    obs = ForceObserver(gen.fast("force_observer_step"), n=gen.n, theta=gen.theta_nominal,
                        **settings)
    rates = []
    for _ in range(repeats):
        begin = time.perf_counter()
        for k in range(samples):
            obs.step(k * 1e-3, 0.3 + 0.2 * np.sin(1e-3 * k * np.arange(1, gen.n + 1)),
                     np.zeros(gen.n))
        obs.finish()
        rates.append(samples / (time.perf_counter() - begin) / 1e3)
    out["force_observer_python_khz"] = statistics.median(rates)
    out["force_observer_python_engine"] = obs.engine
    return out
