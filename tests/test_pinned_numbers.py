"""The commands' numbers, pinned bit for bit before the package moved under one import name
(commit 2016b8e): a refactor of the layout must not change a single bit of what a user gets.

Each case runs ``itogen … --json`` in this process and compares its JSON with
``tests/golden/pinned_2016b8e.json`` exactly (JSON floats round-trip), leaving out what
measures this machine (wall time, samples/s, timings) and the cache folder's path. The two
records a case writes (the contact scenario's, and force.csv) are compared by their sha256.

The generated C is compiled with ``-std=c99``, which keeps ``a*b + c`` unfused whatever the
CPU, so the numbers are the same on another x86-64 machine with the same numpy and scipy, once
numpy's AVX-512 kernels are off: on a CPU that has them (this project's CI machine since
2026-12-25) numpy's sums round differently, and the force case's noise fit ended 1e-5 away
from its AVX2 numbers (σ_q 9.866110e-06 against 9.865980e-06). So the cases run in a process of
their own with ``NPY_DISABLE_CPU_FEATURES`` naming numpy's AVX-512 targets (:func:`pinned_env`).
To pin anew after a change that is meant to change results, run
``python -m tests.test_pinned_numbers`` and say in the commit why they changed.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from itogen.runtime.robots import robot_path

ROOT = Path(__file__).resolve().parent
GOLDEN = ROOT / "golden" / "pinned_2016b8e.json"
#: The packaged robots' folder (panda_arm.urdf and double_pendulum.urdf ship with itogen).
ROBOTS = robot_path("panda_arm").parent
#: What a summary holds that measures the machine, not the result.
VOLATILE = ("wall_time_s", "samples_per_s", "timings_s")

LAWS = ("thesis", "lyapunov", "fixed", "workbook")
CASES: dict[str, list[str]] = {
    **{f"simulate {sc} {law}": ["simulate", "--scenario", sc, "--law", law, "--seeds", "2",
                                 "--executor", "serial"]
       for sc in ("test-a", "test-b") for law in LAWS},
    "simulate --urdf panda_arm": ["simulate", "--urdf", "{robots}/panda_arm.urdf", "--seeds",
                                  "2", "--executor", "serial"],
    "estimate ch6": ["estimate", "--scenario", "ch6"],
    "simulate contact double_pendulum": ["simulate", "--urdf", "{robots}/double_pendulum.urdf",
                                         "--scenario", "contact", "--link", "link2",
                                         "--out", "{out}/contact"],
    "force on the contact record": ["force", "--urdf", "{robots}/double_pendulum.urdf",
                                    "--data", "{out}/contact/contact.csv", "--out",
                                    "{out}/force"],
}
#: Files a case writes, compared by their bytes' sha256.
FILES = {"simulate contact double_pendulum": "contact/contact.csv",
         "force on the contact record": "force/force.csv"}


def _stable(value):
    """``value`` without what measures the machine or names the cache folder."""
    if isinstance(value, dict):
        return {k: _stable(v) for k, v in value.items()
                if k not in VOLATILE and not (k == "model" and "/" in str(v))}
    if isinstance(value, list):
        return [_stable(v) for v in value]
    return value


def run_cases(out: Path) -> dict:
    """Every case's stable JSON, and the sha256 of the files it writes."""
    from itogen.runtime.cli import main

    results = {}
    for name, argv in CASES.items():
        args = [a.format(robots=ROBOTS, out=out) for a in argv] + ["--json"]
        stdout = io.StringIO()
        with contextlib.redirect_stdout(stdout):
            code = main(args)
        assert code == 0, (name, code)
        results[name] = {"json": _stable(json.loads(stdout.getvalue()))}
        if name in FILES:
            data = (out / FILES[name]).read_bytes()
            results[name]["sha256"] = hashlib.sha256(data).hexdigest()
    return results


def pinned_env() -> dict:
    """The environment the numbers are measured in: this one, with numpy's dispatched targets
    beyond AVX2 (AVX-512's, ``X86_V4`` and on: as numpy names them) disabled."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__
    except ImportError:                                   # numpy 1.x
        from numpy.core._multiarray_umath import __cpu_dispatch__
    wide = [f for f in __cpu_dispatch__ if "AVX512" in f or f == "X86_V4"]
    return {**os.environ, "NPY_DISABLE_CPU_FEATURES": " ".join(wide)}


def measure_apart(out: Path) -> dict:
    """:func:`run_cases` in a process of its own, in :func:`pinned_env`."""
    proc = subprocess.run([sys.executable, "-m", "tests.test_pinned_numbers", "--measure",
                           str(out)], env=pinned_env(), cwd=ROOT.parent, capture_output=True,
                          text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads(proc.stdout)


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    return measure_apart(tmp_path_factory.mktemp("pinned"))


@pytest.fixture(scope="module")
def pinned():
    return json.loads(GOLDEN.read_text())


@pytest.mark.parametrize("case", list(CASES))
def test_numbers_are_the_pinned_ones(case, measured, pinned):
    assert measured[case]["json"] == pinned[case]["json"], _first_difference(
        measured[case]["json"], pinned[case]["json"])
    assert measured[case].get("sha256") == pinned[case].get("sha256"), FILES.get(case)


def _first_difference(a, b, where="") -> str:
    """Where two JSON values first differ, and how."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                return _first_difference(a.get(k), b.get(k), f"{where}.{k}")
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for k, (x, y) in enumerate(zip(a, b)):
            if x != y:
                return _first_difference(x, y, f"{where}[{k}]")
    return f"{where or 'value'}: {a!r} ≠ pinned {b!r}"


if __name__ == "__main__":
    import tempfile

    if sys.argv[1:2] == ["--measure"]:                  # measure_apart's process
        print(json.dumps(run_cases(Path(sys.argv[2]))))
        sys.exit(0)
    with tempfile.TemporaryDirectory() as folder:
        GOLDEN.write_text(json.dumps(measure_apart(Path(folder)), indent=1) + "\n")
    print(f"wrote {GOLDEN}", file=sys.stderr)
