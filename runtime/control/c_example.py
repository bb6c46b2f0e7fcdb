"""``itogen c-example``: a self-contained folder that builds and runs a generated control step in C.

The folder holds the generated sources of one law, the hand-written loop program
(``runtime/c/control_loop.c``), a Makefile with the strict flags, a CMakeLists.txt (the step as
a static library, the loop program linked to it, the same warnings), the parameters and initial
observer state, the measurements of a simulated run, and the outputs Python computed for them.
"""

from __future__ import annotations

import copy
import re
import shutil
from pathlib import Path

import numpy as np

from itogen.runtime.control.simulate import initial_state, loop_suffix, run_seed
from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.loader import load
from itogen.runtime.core.scenario import Scenario, load_scenario

PROGRAM = Path(__file__).resolve().parents[1] / "c" / "control_loop.c"
COMPARE = PROGRAM.with_name("compare_outputs.c")     # make run and ctest: outputs = expected?
CFLAGS = "-std=c99 -Wall -Wextra -Werror -O2"

MAKEFILE = f"""\
# Written by `itogen c-example`. `make` builds control_loop; `make run` replays inputs.txt
# and fails unless outputs.txt equals expected.txt to 1e-12.
CC ?= cc
CFLAGS ?= {CFLAGS}

control_loop: control_loop.c law.h {{source}}
\t$(CC) $(CFLAGS) -o $@ control_loop.c {{source}} -lm

compare_outputs: compare_outputs.c
\t$(CC) $(CFLAGS) -o $@ compare_outputs.c -lm

run: control_loop compare_outputs
\t./control_loop params.txt inputs.txt outputs.txt
\t./compare_outputs outputs.txt expected.txt 1e-12

realtime: control_loop
\t./control_loop params.txt inputs.txt outputs.txt 1000

clean:
\trm -f control_loop compare_outputs outputs.txt

.PHONY: run realtime clean
"""


#: The CMake lines of both examples' compiler flags: the Makefile's -Wall -Wextra -Werror for
#: GCC and Clang in _itogen_warnings, the maths library in _itogen_libm.
CMAKE_TOOLCHAIN = """\
set(_itogen_warnings "")
if(CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
  set(_itogen_warnings -Wall -Wextra -Werror)
endif()
set(_itogen_libm "")
if(UNIX)
  set(_itogen_libm m)
endif()
"""

# {lib}: the library target, {source}/{header}: the generated step; doubled braces are
# CMake's own. The loop program, `run` and the CTest test exist only when the folder is the
# top-level project (or ITOGEN_EXAMPLE_LOOP=ON), so add_subdirectory() of two folders is fine.
CMAKELISTS = """\
# Written by `itogen c-example`.
#   cmake -S . -B build && cmake --build build
# builds the static library {lib} (the generated step) and control_loop linked to it;
#   cmake --build build --target run      (or: cd build && ctest)
# replays inputs.txt into build/outputs.txt and fails unless it equals expected.txt to
# 1e-12. From another project:
#   add_subdirectory(this_folder)
#   target_link_libraries(your_target PRIVATE {lib})
cmake_minimum_required(VERSION 3.13)
project({lib} LANGUAGES C)

if(CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR)
  set(_itogen_top ON)
  if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
    set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
  endif()
else()
  set(_itogen_top OFF)
endif()
option(ITOGEN_EXAMPLE_LOOP "build control_loop and its run target" ${{_itogen_top}})

# The Makefile's -std=c99 -Wall -Wextra -Werror, for GCC and Clang (PRIVATE: a consumer's
# own flags are left alone).
{toolchain}
add_library({lib} STATIC {source} {header})
target_include_directories({lib} PUBLIC ${{CMAKE_CURRENT_SOURCE_DIR}})
target_link_libraries({lib} PUBLIC ${{_itogen_libm}})
target_compile_options({lib} PRIVATE ${{_itogen_warnings}})
set_target_properties({lib} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF
                      POSITION_INDEPENDENT_CODE ON)

if(ITOGEN_EXAMPLE_LOOP)
  add_executable(control_loop control_loop.c law.h)
  target_link_libraries(control_loop PRIVATE {lib} ${{_itogen_libm}})
  target_compile_options(control_loop PRIVATE ${{_itogen_warnings}})
  set_target_properties(control_loop PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON
                        C_EXTENSIONS OFF)
  set(_itogen_args ${{CMAKE_CURRENT_SOURCE_DIR}}/params.txt ${{CMAKE_CURRENT_SOURCE_DIR}}/inputs.txt
      ${{CMAKE_CURRENT_BINARY_DIR}}/outputs.txt)
  add_executable(compare_outputs compare_outputs.c)
  target_link_libraries(compare_outputs PRIVATE ${{_itogen_libm}})
  target_compile_options(compare_outputs PRIVATE ${{_itogen_warnings}})
  set_target_properties(compare_outputs PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON
                        C_EXTENSIONS OFF)
  set(_itogen_compare ${{CMAKE_CURRENT_BINARY_DIR}}/outputs.txt
      ${{CMAKE_CURRENT_SOURCE_DIR}}/expected.txt 1e-12)
  add_custom_target(run COMMAND control_loop ${{_itogen_args}}
                    COMMAND compare_outputs ${{_itogen_compare}}
                    DEPENDS control_loop compare_outputs
                    COMMENT "replaying inputs.txt into outputs.txt" VERBATIM)
  add_custom_target(realtime COMMAND control_loop ${{_itogen_args}} 1000 DEPENDS control_loop
                    COMMENT "replaying inputs.txt at 1 kHz" VERBATIM)
  if(_itogen_top)
    enable_testing()
    add_test(NAME replay COMMAND control_loop ${{_itogen_args}})
    add_test(NAME compare COMMAND compare_outputs ${{_itogen_compare}})
    set_tests_properties(replay PROPERTIES FIXTURES_SETUP outputs)
    set_tests_properties(compare PROPERTIES FIXTURES_REQUIRED outputs)
  endif()
endif()
"""


def cmake_target(model: str, suffix: str) -> str:
    """The library's CMake target: ``itogen_<model>_<step suffix>`` in the letters CMake allows."""
    return re.sub(r"[^A-Za-z0-9_]", "_", f"itogen_{model}_{suffix}")


def _rows(*blocks) -> str:
    data = np.vstack(blocks).T
    return "\n".join(" ".join(f"{v:.17g}" for v in row) for row in data) + "\n"


def write_c_example(out: str | Path, *, law: str = "lyapunov",
                    scenario: str | Scenario = "test-a", model: str | None = None,
                    samples: int = 2000, seed: int = 0,
                    cache_dir: str | Path | None = None) -> Path:
    """Write the example folder; return it. ``scenario``: a name, a TOML path or a
    :class:`~runtime.core.scenario.Scenario` (a copy is taken); ``cache_dir``: where the
    model's C is compiled for the run that makes the expected outputs (as
    :func:`~runtime.core.loader.load` takes it)."""
    sc = (copy.deepcopy(scenario) if isinstance(scenario, Scenario)
          else load_scenario(scenario))
    # Every group compiles on first use: a cold cache compiles only what the example runs
    # (the Phantom's law and kernels: 4 s of compiling instead of 13 s for every eager group).
    gen = load(model or sc.data["model"], groups=(), cache_dir=cache_dir)
    n, lay = gen.n, gen.manifest["layouts"]
    if samples < 1:
        raise ItogenError.naming("{samples} must be at least 1")
    sc.data["duration"] = samples * sc.data["dt"]
    suffix = loop_suffix(gen, law, sc.data["observer"])
    run = run_seed(gen, sc, law, seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    source = f"control_{suffix}.c"
    kernels = gen.manifest.get("kernels")          # what several of the model's files call
    sources = [source] + ([kernels["file"]] if kernels else [])
    for name in sources:
        for file in (name, name[:-2] + ".h"):
            shutil.copyfile(gen.folder / file, out / file)
    for program in (PROGRAM, COMPARE):
        shutil.copyfile(program, out / program.name)
    ctrl = sc.ctrl_vector(lay["ctrl"], n)
    step = getattr(gen, f"control_step_{suffix}")
    (out / "law.h").write_text(
        "/* Written by `itogen c-example`: the generated step control_loop.c runs. */\n"
        f'#include "control_{suffix}.h"\n#define N {n}\n#define CONTROL_N_CTRL {ctrl.size}\n'
        f"#define CONTROL_N_THETA {gen.theta_nominal.size}\n"
        f"#define CONTROL_STEP {gen.symbol(f'control_step_{suffix}')}\n"
        f"#define CONTROL_STEP_work {gen.symbol(f'control_step_{suffix}')}_work\n"
        f"#define CONTROL_SZ_ARG {step.sz_arg()}\n#define CONTROL_SZ_RES {step.sz_res()}\n"
        f"#define CONTROL_SZ_IW {step.sz_iw()}\n#define CONTROL_SZ_W {step.sz_w()}\n")
    (out / "Makefile").write_text(MAKEFILE.format(source=" ".join(sources)))
    lib = cmake_target(gen.name, suffix)
    (out / "CMakeLists.txt").write_text(CMAKELISTS.format(
        lib=lib, source=" ".join(sources), header=" ".join(s[:-2] + ".h" for s in sources),
        toolchain=CMAKE_TOOLCHAIN))
    s0 = initial_state(gen, sc, run.x_d[:, 0])
    parts, k = {}, 0
    for name, size in lay["loop_state"]:
        parts[name] = s0[k:k + size]
        k += size
    params = {"ctrl": ctrl, "theta": gen.theta_nominal, "x_hat": parts["x_hat"],
              "P": parts["P"], "aux": parts["aux"], "tau_prev": parts["tau_prev"],
              "K_prev": parts["K_prev"]}
    (out / "params.txt").write_text("".join(
        f"{key} {v.size} " + " ".join(f"{x:.17g}" for x in v) + "\n" for key, v in params.items()))
    (out / "inputs.txt").write_text(_rows(run.z, run.x_d, run.qddot_d))
    (out / "expected.txt").write_text(_rows(run.x_hat, run.tau, run.Kp, run.Kd, run.status))
    (out / "README.md").write_text(
        f"# itogen C example: control_step_{suffix} ({gen.name})\n\n"
        f"`make` builds `control_loop` with `{CFLAGS}`; `make run` replays the {samples} "
        f"measurements of `inputs.txt` (scenario {sc.name}, seed {seed}) and writes "
        "`outputs.txt`, then `compare_outputs` fails the target unless it equals `expected.txt` "
        "(computed by itogen in Python) to 1e-12 of each column's largest value. "
        "`make realtime` waits for a 1 kHz period between steps.\n\n"
        f"With CMake (3.13 or newer): `cmake -S . -B build && cmake --build build` builds the "
        f"static library `{lib}` (the generated step, this folder as its include directory) "
        "and `control_loop` linked to it, with the same C99 and warning flags; "
        "`cmake --build build --target run` (or `ctest` in `build/`) writes "
        "`build/outputs.txt` and compares it the same way. From your own project: "
        "`add_subdirectory(<this folder>)` and "
        f"`target_link_libraries(your_target PRIVATE {lib})`.\n")
    return out
