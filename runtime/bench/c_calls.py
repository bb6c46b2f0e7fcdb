"""Generated C timed and counted outside Python: a c-example folder's loop program in its
``--bench`` mode, and one generated function in ``runtime/c/call_count.c`` (a C loop, or
valgrind's count of the machine instructions one call executes)."""

from __future__ import annotations

import json
import re
import shutil
import statistics
import subprocess
import tempfile
from pathlib import Path

from itogen.runtime.control.c_example import CFLAGS
from itogen.runtime.core.compile import compiler

#: The hand-written caller of one generated function (runtime/c/call_count.c).
COUNTER = Path(__file__).resolve().parents[1] / "c" / "call_count.c"


def c_loop_ns(folder: Path, steps: int, repeats: int, *,
              objects: list[str] | None = None) -> float:
    """Median ns per step of a c-example folder's program in its ``--bench`` mode, built
    once: by its Makefile, or from ``objects`` (:func:`compile_objects`'s of the step's group:
    the same -O2 code, whose kernels.c the counters can then link too) with the Makefile's
    CFLAGS."""
    program = folder / "control_loop"
    if objects is None:
        subprocess.run(["make", "-s", "-C", str(folder)], check=True, capture_output=True)
    elif not program.is_file():
        subprocess.run([compiler() or "cc", *CFLAGS.split(), "-o", str(program),
                        str(folder / "control_loop.c"), *objects, "-lm"], check=True,
                       capture_output=True)

    def once():
        out = subprocess.run([str(program), "--bench", str(steps),
                              str(folder / "params.txt"), str(folder / "inputs.txt")],
                             check=True, capture_output=True, text=True).stdout
        return json.loads(out)["ns_per_step"]

    return statistics.median(once() for _ in range(repeats))


def _callgrind_total(cmd: list[str], out: Path) -> int | None:
    proc = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                           *cmd], capture_output=True, text=True)
    if proc.returncode != 0:
        return None
    for line in out.read_text().splitlines():
        if line.startswith("summary:") or line.startswith("totals:"):
            return int(line.split()[1])
    return None


def _symbol(folder: Path, group: str, name: str) -> str:
    """The C symbol of function ``name`` as ``<group>.h`` declares it (``itogen_<model>_`` and
    the name; a folder of generated code or a C example's)."""
    header = (folder / f"{group}.h").read_text()
    found = re.findall(r"^int (\w+)\(const casadi_real\*\* arg", header, flags=re.M)
    symbols = [s for s in found if s == name or s.endswith("_" + name)]
    return min(symbols, key=len) if symbols else name


def compile_objects(folder: Path, groups, out: Path) -> dict[str, list[str]]:
    """Each of ``groups``' ``<group>.c`` compiled into the folder ``out`` (-O2, as
    :func:`_counter` compiles them), each with the folder's ``kernels.c`` beside it: the
    object files by group, for several programs of one group to link. An object already in
    ``out`` is reused: the Phantom's kernels.c (335 kB) takes 4 s, more than the rest of a
    counter's build. A group whose C does not build (or every group, without a compiler)
    is left out."""
    cc = compiler()
    if cc is None:
        return {}

    def build(source: Path) -> str | None:
        obj = out / f"{source.stem}.o"
        if not obj.is_file():
            proc = subprocess.run([cc, "-O2", "-std=c99", "-c", "-o", str(obj), str(source)],
                                  capture_output=True)
            if proc.returncode != 0:
                return None
        return str(obj)

    kernels = [build(folder / "kernels.c")] if (folder / "kernels.c").is_file() else []
    if None in kernels:
        return {}
    objects = {group: build(folder / f"{group}.c") for group in groups}
    return {group: [obj, *kernels] for group, obj in objects.items() if obj is not None}


def _counter(folder: Path, group: str, name: str, exe: Path,
             objects: list[str] | None = None) -> bool:
    """Build call_count.c around function ``name`` of ``<group>.c`` into ``exe`` (-O2),
    linking ``objects`` (:func:`compile_objects`'s) or else compiling the group's C and the
    folder's kernels.c with it; False without a compiler or where it does not build."""
    cc = compiler()
    if cc is None:
        return False
    if objects is None:
        kernels = [str(folder / "kernels.c")] if (folder / "kernels.c").is_file() else []
        objects = [str(folder / f"{group}.c"), *kernels]
    build = subprocess.run([cc, "-O2", "-std=c99", f"-DFN={_symbol(folder, group, name)}",
                            "-include", str(folder / f"{group}.h"), "-o", str(exe),
                            str(COUNTER), *objects, "-lm"], capture_output=True)
    return build.returncode == 0


def instructions_per_call(folder: Path, group: str, name: str, *,
                          objects: list[str] | None = None) -> float | None:
    """Machine instructions one call of a generated function executes (valgrind's count,
    repeatable on any machine and load: half the difference of 3 and 1 calls, -O2). None
    without valgrind or a compiler. ``objects``: as :func:`_counter` takes them."""
    if shutil.which("valgrind") is None:
        return None
    with tempfile.TemporaryDirectory(prefix="itogen-count-") as tmp:
        exe = Path(tmp) / "count"
        if not _counter(folder, group, name, exe, objects):
            return None
        one = _callgrind_total([str(exe), "1"], Path(tmp) / "one.out")
        three = _callgrind_total([str(exe), "3"], Path(tmp) / "three.out")
    return None if one is None or three is None else (three - one) / 2


def ns_per_call(folder: Path, group: str, name: str, calls: int, repeats: int, *,
                objects: list[str] | None = None) -> float | None:
    """Median ns per call of a generated function called in a C loop (-O2); None without a
    compiler. ``objects``: as :func:`_counter` takes them."""
    with tempfile.TemporaryDirectory(prefix="itogen-time-") as tmp:
        exe = Path(tmp) / "count"
        if not _counter(folder, group, name, exe, objects):
            return None
        return statistics.median(float(subprocess.run(
            [str(exe), str(calls), "time"], capture_output=True, text=True, check=True).stdout)
            for _ in range(repeats))
