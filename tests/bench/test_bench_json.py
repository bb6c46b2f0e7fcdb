"""``itogen bench --quick --json``: every figure runtime.bench.figures documents is there and
a finite number, and nothing else in the JSON is undocumented."""

from __future__ import annotations

import importlib.util
import json
import math
import shutil
import subprocess
import sys

import pytest

from itogen.runtime.bench import figures
from itogen.runtime.core.compile import cache_dir
from tests.helpers import run_itogen


def _has(tool: str) -> bool:
    return shutil.which(tool) is not None or importlib.util.find_spec(tool) is not None


def _no_constant(name: str):
    raise AssertionError(f"the JSON holds {name}, which is not a number JSON knows")


def _check_figures(where: str, table: dict, documented, *, missing_ok=()) -> list[str]:
    """What is wrong with the figures ``documented`` in ``table``: missing (unless in
    ``missing_ok``), not a number, or null where :data:`figures.NEEDS` does not excuse it."""
    wrong = []
    for key in documented:
        if key not in table:
            if key not in missing_ok:
                wrong.append(f"{where}.{key}: missing")
            continue
        value = table[key]
        if value is None and key in figures.NEEDS and not _has(figures.NEEDS[key]):
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            wrong.append(f"{where}.{key}: {value!r} is not a number")
        elif not math.isfinite(value):
            wrong.append(f"{where}.{key}: {value!r}")
    return wrong


def _undocumented(where: str, table: dict, documented, other=()) -> list[str]:
    return [f"{where}.{key}: not in runtime.bench.figures" for key in table
            if key not in documented and key not in other]


def _check_scaling(sc: dict) -> list[str]:
    wrong = []
    assert sc["rows"], "no scaling rows"
    for row in sc["rows"]:
        where = f"scaling.{row['model']}"
        urdf = not row["model"].startswith("planar_arm")
        documented = {**figures.ROW, **(figures.URDF_ROW if urdf else {})}
        wrong += _check_figures(where, row, documented)
        wrong += _undocumented(where, row, documented,
                               ("model", "n", "diverged", "python_call_backend"))
        if not isinstance(row["n"], int) or row["diverged"] is not False:
            wrong.append(f"{where}: n = {row['n']!r}, diverged = {row['diverged']!r}")
    wrong += _check_figures("scaling.exponents", sc["exponents"], figures.EXPONENTS)
    wrong += _undocumented("scaling.exponents", sc["exponents"], figures.EXPONENTS)
    wrong += _check_figures("scaling.baseline", sc["baseline"], figures.BASELINE)
    wrong += _undocumented("scaling.baseline", sc["baseline"], figures.BASELINE)
    return wrong


def _check_run(stdout: str, added_to_cache: set[str]) -> None:
    """Every documented figure of a quick run's JSON at the top, in each scaling row, the
    exponents and the flat baseline is a finite number (null only where this machine lacks
    the tool figures.NEEDS names); nothing is undocumented; the goals are met, missed or not
    measured; and the arms compiled into caches of their own (the default cache got the
    Phantom's libraries and the call extension, nothing else)."""
    result = json.loads(stdout, parse_constant=_no_constant)
    assert result["quick"] is True
    wrong = _check_figures("", result, figures.TOP, missing_ok=figures.FULL_ONLY)
    wrong += [f"{key}: measured in a quick run" for key in figures.FULL_ONLY if key in result]
    wrong += _undocumented("", result, figures.TOP, ("quick", "scaling", "machine", "goals"))
    wrong += _check_scaling(result["scaling"])
    wrong += [f"goals.{goal}: {met!r}" for goal, met in result["goals"].items()
              if met not in (True, False, None)]
    assert isinstance(result["machine"]["cores"], int) and result["machine"]["cpu"]
    assert not wrong, "\n".join(wrong)
    assert all(name in ("locks", "toolchain") or name.startswith(("phantom_omni-",
                                                                   "_itogen_call-"))
               for name in added_to_cache), sorted(added_to_cache)


def _run_and_check(run) -> None:
    """``run()`` (a subprocess, with the session's cache in its environment) and a check of
    the JSON it prints (:func:`_check_run`)."""
    default = cache_dir()
    before = set(default.iterdir()) if default.is_dir() else set()
    proc = run()
    assert proc.returncode == 0, proc.stderr[-3000:]
    _check_run(proc.stdout, {p.name for p in set(default.iterdir()) - before})


#: ``itogen bench --quick --json`` with the scaling section's arms n = 1, 2 instead of 2, 3,
#: printed as the command prints it.
TRIMMED = ("import json; from itogen.runtime.bench.run import run_bench; "
           "print(json.dumps(run_bench(quick=True, progress=False, planar=(1, 2)), indent=2))")


def test_trimmed_quick_bench_json_is_complete_and_finite(tmp_path):
    """A quick bench, in a subprocess, through library parameters: ``--quick`` with the
    planar arms n = 1, 2 instead of 2, 3, so that the default run stays within its minute
    (37 s here from the session's cold cache, at a load average of 3.5 on 2 cores).
    ``itogen bench --quick`` itself took 52–62 s there, 38–47 s with the Phantom compiled:
    most of it compiles each arm cold, which is the figure and cannot be shortened, and the
    3-joint arm is 12 s of it where the 1-joint one is 5 s. The slow test below runs the
    command as it is. Checks: :func:`_check_run`."""
    _run_and_check(lambda: subprocess.run([sys.executable, "-c", TRIMMED], capture_output=True,
                                          text=True, cwd=tmp_path, timeout=600))


@pytest.mark.slow
def test_quick_bench_command_json_is_complete_and_finite(tmp_path):
    """``itogen bench --quick --json`` as a user runs it (the console script's module);
    checks: :func:`_check_run`."""
    _run_and_check(lambda: run_itogen("bench", "--quick", "--json", cwd=tmp_path, timeout=600))


@pytest.mark.parametrize("value", ["NaN", "Infinity", "-Infinity"])
def test_the_json_is_read_refusing_what_is_not_a_number(value):
    with pytest.raises(AssertionError, match=value):
        json.loads(f'{{"control_step_ns": {value}}}', parse_constant=_no_constant)


def test_the_figure_check_reports_null_nan_and_missing():
    """The checks above can fail: a null, a NaN and a missing figure are each reported."""
    table = dict.fromkeys(figures.TOP, 1.0)
    table["control_step_ns"] = None
    table["numpy_step_us"] = float("nan")
    del table["nlp_seconds"]
    assert _check_figures("", table, figures.TOP) == [
        ".control_step_ns: None is not a number", ".numpy_step_us: nan",
        ".nlp_seconds: missing"]
