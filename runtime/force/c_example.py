"""``itogen c-example --force``: a self-contained folder that builds the force observer in C and
runs it over a record, to force.csv's online columns.

The folder holds the model's generated ``force`` group (the EKF's step) and its kernels, the
hand-written stream (``runtime/c/force_stream.c``: the lag's recursion, the σ and the χ² test;
``runtime/c/force_imm.c``, the two modes' filter, for the levels of an ``--imm`` run) and loop
program (``runtime/c/force_observer.c``), ``force_levels.h`` with what ``itogen force
--json`` estimated, a record and the online columns Python computed for it
(``expected.csv``), a Makefile and a CMakeLists.txt whose CTest compares the two.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np

from itogen.runtime.control.c_example import CMAKE_TOOLCHAIN, cmake_target
from itogen.runtime.core.errors import ItogenError

SOURCES = Path(__file__).resolve().parents[1] / "c"
#: What the folder builds with: C99, every warning an error, the compiler's full optimisation.
CFLAGS = "-std=c99 -Wall -Wextra -Werror -O3"
#: |C − Python| the comparison allows [N·m] (they agree to ~1e-12).
TOLERANCE = 1e-6
#: Added where the compiler takes them: the program is built where it runs, for its CPU's
#: vector units, and a·b + c is one fused multiply-add (a fifth fewer instructions a sample of
#: two modes, each product rounded once).
FAST = ("-march=native", "-ffp-contract=fast")


def takes(cc: str, flags) -> bool:
    """Whether ``cc`` takes ``flags`` (preprocessing an empty file with them, as the Makefile
    asks it)."""
    return subprocess.run([cc, *flags, "-E", "-x", "c", os.devnull],
                          capture_output=True).returncode == 0


def fast_flags(cc: str) -> list[str]:
    """:data:`FAST`, where ``cc`` takes them, else none."""
    return list(FAST) if takes(cc, FAST) else []

MAKEFILE = f"""\
# Written by `itogen c-example --force`. `make` builds force_observer; `make check` runs it
# over record.csv and fails unless its output equals expected.csv to {TOLERANCE:g} N·m.
CC ?= cc
# -march=native -ffp-contract=fast where the compiler takes them: the program is built where
# it runs, for its CPU's vector units, and a*b + c is one fused multiply-add
NATIVE := $(shell $(CC) {{fast}} -E -x c /dev/null >/dev/null 2>&1 && echo {{fast}})
CFLAGS ?= {CFLAGS} $(NATIVE)
SOURCES = force_stream.c force_imm.c {{sources}}

force_observer: force_observer.c force_levels.h force_stream.h force_imm.h $(SOURCES)
\t$(CC) $(CFLAGS) -o $@ force_observer.c $(SOURCES) -lm

compare_force: compare_force.c
\t$(CC) $(CFLAGS) -o $@ compare_force.c -lm

check: force_observer compare_force
\t./force_observer record.csv out.csv
\t./compare_force out.csv expected.csv {TOLERANCE:g}

clean:
\trm -f force_observer compare_force out.csv

.PHONY: check clean
"""

CMAKELISTS = """\
# Written by `itogen c-example --force`.
#   cmake -S . -B build && cmake --build build && (cd build && ctest)
# builds the static library {lib} (the generated step and the stream), force_observer linked
# to it, and a test that runs it over record.csv and compares with expected.csv.
cmake_minimum_required(VERSION 3.13)
project({lib} LANGUAGES C)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
{toolchain}# -march=native where the compiler takes it: built where it runs, for its CPU; and
# -ffp-contract=fast: a*b + c as one fused multiply-add
include(CheckCCompilerFlag)
check_c_compiler_flag(-march=native _itogen_native)
if(_itogen_native)
  list(APPEND _itogen_warnings -march=native)
endif()
check_c_compiler_flag(-ffp-contract=fast _itogen_contract)
if(_itogen_contract)
  list(APPEND _itogen_warnings -ffp-contract=fast)
endif()
add_library({lib} STATIC force_stream.c force_imm.c {sources})
target_include_directories({lib} PUBLIC ${{CMAKE_CURRENT_SOURCE_DIR}})
target_link_libraries({lib} PUBLIC ${{_itogen_libm}})
target_compile_options({lib} PRIVATE ${{_itogen_warnings}})
set_target_properties({lib} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
foreach(_program force_observer compare_force)
  add_executable(${{_program}} ${{_program}}.c)
  target_link_libraries(${{_program}} PRIVATE {lib} ${{_itogen_libm}})
  target_compile_options(${{_program}} PRIVATE ${{_itogen_warnings}})
  set_target_properties(${{_program}} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON
                        C_EXTENSIONS OFF)
endforeach()
enable_testing()
add_test(NAME replay COMMAND force_observer ${{CMAKE_CURRENT_SOURCE_DIR}}/record.csv
         ${{CMAKE_CURRENT_BINARY_DIR}}/out.csv)
add_test(NAME compare COMMAND compare_force ${{CMAKE_CURRENT_BINARY_DIR}}/out.csv
         ${{CMAKE_CURRENT_SOURCE_DIR}}/expected.csv {tolerance})
set_tests_properties(replay PROPERTIES FIXTURES_SETUP out)
set_tests_properties(compare PROPERTIES FIXTURES_REQUIRED out)
"""


def _array(values) -> str:
    return "{" + ", ".join(f"{float(v):.17g}" for v in np.ravel(values, order="F")) + "}"


def levels_header(gen, settings: dict, *, source: str) -> str:
    """force_levels.h: the step's symbol, sizes and ports, the shared inputs, lag, band (floor
    and scale), dead zone, threshold and two modes (where it has them) of ``settings``
    (:func:`runtime.force.levels.observer_settings`)."""
    import scipy.stats

    from itogen.runtime.force.ekf import _shared
    from itogen.runtime.force.stream_c import STREAM_INPUTS, STREAM_OUTPUTS

    n, step = gen.n, gen.force_observer_step
    symbol = gen.symbol("force_observer_step")
    names_in, names_out = step.name_in(), step.name_out()
    shared = _shared(settings["levels"], n, settings["dt"], gen.theta_nominal, None,
                     settings["coulomb"])
    ports = [names_in.index(k) for k in STREAM_INPUTS] + [names_out.index(k)
                                                          for k in STREAM_OUTPUTS]
    threshold = scipy.stats.chi2.ppf(1 - settings["alpha"], n)
    joints = gen.manifest.get("joint_names") or [str(j + 1) for j in range(n)]
    lines = [f"/* Written by `itogen c-example --force` from {source}: the generated step "
             "force_observer.c runs, and the levels it runs at. */",
             "#ifndef FORCE_LEVELS_H", "#define FORCE_LEVELS_H",
             f'#include "{Path(group_file(gen)).stem}.h"', '#include "force_stream.h"',
             '#include "force_imm.h"',
             f"#define N {n}",
             f"#define FORCE_LAG {settings['lag']}", f"#define FORCE_DT {settings['dt']:.17g}",
             f"#define FORCE_STEP {symbol}", f"#define FORCE_STEP_work {symbol}_work",
             f"#define FORCE_N_IN {step.n_in()}", f"#define FORCE_SZ_ARG {step.sz_arg()}",
             "#define FORCE_PORTS {" + ", ".join(map(str, ports)) + "}",
             f"#define FORCE_THRESHOLD {threshold:.17g} /* chi2_{n} quantile, 1 - alpha = "
             f"1 - {settings['alpha']:g} */",
             f"#define FORCE_SIGMA_Q {settings['levels'].sigma_q:.17g}",
             f"#define FORCE_SIGMA_F0 {settings['levels'].sigma_f0:.17g}",
             f"static const double FORCE_FLOOR[N] = {_array(settings['floor'])};",
             "/* Each sigma's scale in the band (1: the filter's own). */",
             f"static const double FORCE_SCALE[N] = "
             f"{_array(np.ones(n) if settings.get('scale') is None else settings['scale'])};",
             "/* The chi-square test's dead zone: the declared dry friction [N m] (0: none). */",
             f"static const double FORCE_DEAD_ZONE[N] = "
             f"{_array(settings.get('dead_zone') or [0.0] * n)};",
             "static const char* const FORCE_JOINTS[N] = {"
             + ", ".join(f'"{j}"' for j in joints) + "};"]
    modes = []
    if settings.get("modes") is not None:       # two modes: their σ_f, the switching
        from itogen.runtime.force.stream_c import mode_arrays

        arrays = mode_arrays(shared, settings["levels"], n, settings["modes"], settings["dt"])
        lines += ["/* Two modes (`itogen force --imm`): the step's sigma_f in the free and the "
                  "contact mode, the transition matrix (column-major), the modes' start. */",
                  *(f"static const double {name}[] = {_array(a)};" for name, a in zip(
                      ("FORCE_SIGMA_FREE", "FORCE_SIGMA_CONTACT", "FORCE_TRANSITIONS",
                       "FORCE_MODE_START"), arrays))]
        modes = [f"  if (s && itogen_force_stream_modes(s, {names_in.index('sigma_f')}, "
                 "FORCE_SIGMA_FREE, FORCE_SIGMA_CONTACT,",
                 "                                   FORCE_TRANSITIONS, FORCE_MODE_START)) {",
                 "    itogen_force_stream_free(s);", "    return NULL;", "  }",
                 *_halves_lines(gen, set(shared) - set(STREAM_INPUTS))]
    fill = []
    for k, name in enumerate(names_in):
        if name in STREAM_INPUTS:
            continue
        lines.append(f"static const double force_in_{name}[] = {_array(shared[name])};")
        fill.append(f"  fixed[{k}] = force_in_{name};")
    lines += ["/* The step's inputs that every sample shares, by port. */",
              "static void force_fixed_inputs(const double** fixed) {", *fill, "}",
              "/* The stream at these levels (NULL where memory runs out). */",
              "static itogen_force_stream* force_stream_new(void) {",
              "  const int ports[ITOGEN_FORCE_PORTS] = FORCE_PORTS;",
              "  long long sz_arg, sz_res, sz_iw, sz_w;",
              "  const double* fixed[FORCE_SZ_ARG] = {0};",
              "  FORCE_STEP_work(&sz_arg, &sz_res, &sz_iw, &sz_w);",
              "  force_fixed_inputs(fixed);",
              "  itogen_force_stream* s = itogen_force_stream_new(",
              "      N, FORCE_LAG, FORCE_STEP, ports, sz_arg, sz_res, sz_iw, sz_w, fixed, "
              "FORCE_FLOOR,",
              "      FORCE_THRESHOLD, FORCE_SIGMA_Q, FORCE_SIGMA_F0);",
              "  if (s) {",
              "    itogen_force_stream_dead_zone(s, FORCE_DEAD_ZONE);",
              "    itogen_force_stream_band_scale(s, FORCE_SCALE);",
              "  }", *modes,
              "  return s;", "}", "#endif", ""]
    return "\n".join(lines)


def _halves_lines(gen, shared: set) -> list[str]:
    """force_stream_new's lines that give the two-mode filter the step's update and
    prediction generated apart, and the noise of a change of σ_f where the model has it (none
    where the model has no halves)."""
    from itogen.runtime.force.imm_c import HALVES, NOISE_PORTS, PREDICT_PORTS, UPDATE_PORTS

    names = [name for name in HALVES if name in gen.manifest["functions"]]
    if names[:2] != list(HALVES[:2]):
        return []
    lines = ["  if (s) {  /* the step's update and prediction generated apart */",
             f"    long long sizes[{len(names)}][4];", f"    int ports[{len(names)}][7];"]
    for k, (name, (inputs, outputs)) in enumerate(zip(names, (UPDATE_PORTS, PREDICT_PORTS,
                                                              NOISE_PORTS))):
        fn, symbol = getattr(gen, name), gen.symbol(name)
        ports = [fn.name_in().index(i) for i in inputs] + [fn.name_out().index(o)
                                                           for o in outputs]
        lines += [f"    const double* fixed_{k}[{fn.sz_arg()}] = {{0}};",
                  f"    {symbol}_work(&sizes[{k}][0], &sizes[{k}][1], &sizes[{k}][2], "
                  f"&sizes[{k}][3]);",
                  *(f"    ports[{k}][{i}] = {v};" for i, v in enumerate(ports)),
                  *(f"    fixed_{k}[{i}] = force_in_{port};"
                    for i, port in enumerate(fn.name_in()) if port in shared)]
    calls = [f"itogen_imm_halves(itogen_force_stream_imm(s), {gen.symbol(names[0])}, ports[0], "
             f"sizes[0], fixed_0,\n                          {gen.symbol(names[1])}, ports[1], "
             "sizes[1], fixed_1)"]
    if len(names) > 2:
        calls.append(f"itogen_imm_mode_noise(itogen_force_stream_imm(s), "
                     f"{gen.symbol(names[2])}, ports[2], sizes[2],\n"
                     "                              fixed_2)")
    either = " ||\n        ".join(calls)
    lines += [f"    if ({either}) {{",
              "      itogen_force_stream_free(s);", "      return NULL;", "    }", "  }"]
    return lines


def group_file(gen) -> str:
    """The generated source that holds ``force_observer_step``."""
    return f"{gen.manifest['functions']['force_observer_step']['group']}.c"


def write_force_example(out, *, model, levels, data, samples: int | None = None,
                        lag=None, alpha=None) -> Path:
    """Write the folder for the generated ``model`` (a folder or name) at ``levels`` (what
    ``itogen force --json`` printed: a path or its dict), with the record ``data`` (its
    first ``samples``; all by default) and Python's online columns for it; return it."""
    from itogen.runtime.core.loader import load
    from itogen.runtime.force.levels import observer_settings, read_levels
    from itogen.runtime.force.online import online_columns
    from itogen.runtime.force.record import ForceRecord, read_force_record, write_force_record

    document = read_levels(levels)
    if document.get("contact_link"):
        raise ItogenError.naming("{levels} are of an `itogen force --contact-link` run; the C "
                                 "program takes the joint torques' observer only: take the "
                                 "levels of a run without --contact-link")
    gen = load(str(model))
    joints = list(gen.manifest.get("joint_names") or [str(j + 1) for j in range(gen.n)])
    settings = observer_settings(document, joints, lag=lag, alpha=alpha)
    rec = read_force_record(data, joints)
    if samples is not None:
        if samples < 1:
            raise ItogenError.naming("{samples} must be at least 1")
        rec = ForceRecord(t=rec.t[:samples], q=rec.q[:samples], tau=rec.tau[:samples],
                          dt=rec.dt)
    if abs(rec.dt - settings["dt"]) > 1e-6 * settings["dt"]:
        raise ItogenError.naming(f"{{data}} is sampled every {rec.dt:.6g} s, its {{levels}} "
                                 f"every {settings['dt']:.6g} s: estimate the levels on a "
                                 "record of the same rate")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sources = [group_file(gen)] + ([gen.manifest["kernels"]["file"]]
                                   if gen.manifest.get("kernels") else [])
    for name in sources:
        for file in (name, name[:-2] + ".h"):
            shutil.copyfile(gen.folder / file, out / file)
    for name in ("force_stream.c", "force_stream.h", "force_imm.c", "force_imm.h",
                 "force_observer.c", "compare_force.c"):
        shutil.copyfile(SOURCES / name, out / name)
    (out / "force_levels.h").write_text(levels_header(
        gen, settings, source=levels if isinstance(levels, str | Path) else "its levels"))
    write_force_record(out / "record.csv", ForceRecord(t=rec.t, q=rec.q, tau=rec.tau,
                                                       dt=rec.dt), joints)
    tau, sigma, contact = online_columns(gen, rec, settings)
    names = ["t"] + [f"online_{kind}_{j + 1}" for j in range(gen.n)
                     for kind in ("tau", "sigma")] + ["contact"]
    blocks = [rec.t[:, None]] + [np.stack([tau[:, j], sigma[:, j]], 1)
                                 for j in range(gen.n)] + [contact[:, None].astype(float)]
    with open(out / "expected.csv", "w") as f:
        f.write(",".join(names) + "\n")
        for row, flag in zip(np.hstack(blocks[:-1]), contact):
            f.write(",".join(f"{v:.17g}" for v in row) + f",{int(flag)}\n")
    (out / "Makefile").write_text(MAKEFILE.format(sources=" ".join(sources), fast=" ".join(FAST)))
    lib = cmake_target(gen.name, "force_observer")
    (out / "CMakeLists.txt").write_text(CMAKELISTS.format(
        lib=lib, sources=" ".join(sources), tolerance=f"{TOLERANCE:g}", toolchain=CMAKE_TOOLCHAIN))
    (out / "README.md").write_text(
        f"# itogen C example: the force observer of {gen.name}\n\n"
        f"`make` builds `force_observer` with `{CFLAGS}`, and `{' '.join(FAST)}` where the "
        "compiler takes them (the program is built for the CPU it runs on, with fused "
        "multiply-adds). "
        "`./force_observer RECORD.csv > out.csv` writes, for each sample, τ_ext from the "
        "data up to t + lag "
        f"({settings['lag']} samples), its 1σ and the χ² contact test, with force.csv's "
        "online column names; on stderr the µs per step and the overruns of a 1 kHz period. "
        + ("The levels are an `--imm` run's: the program runs the two modes (force_imm.c, "
           "over the step's update and prediction generated apart). "
           if settings.get("modes") is not None else "") +
        "`make check` runs it over `record.csv` and fails unless `out.csv` equals "
        f"`expected.csv` (itogen's online columns, computed in Python by the backward "
        f"recursion) to {TOLERANCE:g} N·m.\n\n"
        "With CMake: `cmake -S . -B build && cmake --build build && (cd build && ctest)`.\n")
    return out
