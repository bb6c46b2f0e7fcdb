"""``itogen c-example``: the hand-written C loop builds strictly (make and CMake) and replays
Python's outputs."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from itogen.runtime.control.c_example import CFLAGS, write_c_example
from itogen.runtime.core.folders import resolve_folder as folder_of
from itogen.runtime.core.loader import read_manifest
from tests.helpers import robot_urdf

pytestmark = pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None,
                                reason="needs cc and make")

STRICT = "-std=c99 -Wall -Wextra -Werror -O2"
SAMPLES = 300
CMAKE = shutil.which("cmake")      # the `test` extra installs it (pip's cmake) into CI's venv
needs_cmake = pytest.mark.skipif(CMAKE is None, reason="needs cmake on PATH "
                                 "(pip install cmake, or the system's)")


def clean_env():
    """The environment without CC, CFLAGS, MAKEFLAGS: the folder's own flags apply."""
    return {k: v for k, v in os.environ.items() if k not in ("CFLAGS", "CC", "MAKEFLAGS")}


def make(folder, *targets):
    """``make`` with the Makefile's own flags."""
    return subprocess.run(["make", "-C", str(folder), *targets], capture_output=True, text=True,
                          env=clean_env(), timeout=300)


def cmake(*args, cwd=None):
    return subprocess.run([CMAKE, *map(str, args)], capture_output=True, text=True,
                          env=clean_env(), timeout=600, cwd=cwd)


def cmake_build(source, build):
    """Configure (Release) and build ``source`` into ``build``; the build's verbose output."""
    conf = cmake("-S", source, "-B", build, "-DCMAKE_BUILD_TYPE=Release")
    assert conf.returncode == 0, conf.stdout + conf.stderr
    assert "warning" not in conf.stderr.lower(), conf.stderr
    done = cmake("--build", build, "--verbose")
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout + done.stderr


@pytest.fixture(scope="module", params=["lyapunov", "thesis"])
def example(request, tmp_path_factory):
    """An example folder for one law, built by ``make``; the law and the build's output."""
    folder = write_c_example(tmp_path_factory.mktemp(f"c-{request.param}") / "example",
                             law=request.param, samples=SAMPLES)
    build = make(folder)
    return request.param, folder, build


def test_builds_with_strict_flags(example):
    law, folder, build = example
    assert CFLAGS == STRICT
    assert build.returncode == 0, build.stdout + build.stderr
    assert STRICT in build.stdout, build.stdout          # the compile line make printed
    assert "warning" not in (build.stdout + build.stderr).lower()
    assert (folder / "control_loop").is_file()
    assert f"control_step_{law}" in (folder / "law.h").read_text()


def read_rows(path):
    return np.loadtxt(path, ndmin=2)


def test_outputs_equal_expected(example):
    law, folder, build = example
    assert build.returncode == 0, build.stderr
    run = make(folder, "run")
    assert run.returncode == 0, run.stdout + run.stderr
    assert f"{SAMPLES} steps" in run.stderr
    assert "outputs.txt equals expected.txt" in run.stdout, run.stdout     # make run compared
    assert_outputs_equal_expected(law, folder / "outputs.txt", folder / "expected.txt")


def nudged(expected_file, out, relative, row=7, column=1, status=False):
    """A copy of expected.txt with one value changed by ``relative`` of its column's largest
    value (or, with ``status``, that row's status flag flipped)."""
    rows = read_rows(expected_file)
    if status:
        rows[row, -1] = 1.0 - rows[row, -1] if rows[row, -1] in (0.0, 1.0) else 0.0
    else:
        rows[row, column] += relative * np.abs(rows[:, column]).max()
    np.savetxt(out, rows, fmt="%.17g")
    return out


@pytest.mark.parametrize(("relative", "status", "fails"), [
    (5e-13, False, False), (1e-9, False, True), (0.0, True, True)],
    ids=["within_1e-12", "off_by_1e-9", "status_flag"])
def test_make_run_fails_unless_outputs_equal_expected(example, relative, status, fails):
    """make run used to pass whatever the loop wrote. The loop's own output is compared with
    an expected.txt nudged in one value: within the stated 1e-12 it passes, beyond it (or a
    status flag changed) make run exits non-zero, naming the column or row."""
    law, folder, build = example
    assert build.returncode == 0, build.stderr
    original = (folder / "expected.txt").read_text()
    try:
        nudged(folder / "expected.txt", folder / "expected.txt", relative, status=status)
        run = make(folder, "run")
    finally:
        (folder / "expected.txt").write_text(original)
    assert (run.returncode != 0) is fails, run.stdout + run.stderr
    if fails:
        assert "differs from expected.txt" in run.stdout, run.stdout
        assert ("status flags" if status else "column 2 is off by") in run.stdout, run.stdout


def assert_outputs_equal_expected(law, outputs, expected_file, samples=SAMPLES, n=2):
    got, expected = read_rows(outputs), read_rows(expected_file)
    assert expected.shape == (samples, 2 * n + n + 2 * n * n + 1)
    assert got.shape == expected.shape
    # Per column (x̂, τ, Kp, Kd entries, status), relative to the column's size.
    scale = np.maximum(np.abs(expected).max(axis=0), np.finfo(float).tiny)
    err = np.abs(got - expected).max(axis=0) / scale
    assert np.all(err <= 1e-12), f"{law}: worst relative error per column {err}"
    assert np.array_equal(got[:, -1], expected[:, -1]), "status flags differ"
    spread = np.ptp(expected[:, 3 * n:-1], axis=0).max()
    if law == "fixed":
        assert spread == 0, "the fixed law's gains are constant"
    else:
        assert spread > 0, f"the gains of the {law} law vary"


def edit_params(folder, key, transform):
    lines = (folder / "params.txt").read_text().splitlines()
    out = [transform(line) if line.split()[0] == key else line for line in lines]
    bad = folder / f"params_{key}.txt"
    bad.write_text("\n".join(out) + "\n")
    return bad


def drop_last_value(line):
    key, count, *values = line.split()
    return " ".join([key, str(int(count) - 1), *values[:-1]])


@pytest.mark.parametrize(("key", "transform", "needle"), [
    ("ctrl", drop_last_value, "ctrl has {size_1} values, expected {size}"),
    ("theta", drop_last_value, "theta has 7 values, expected 8"),
    ("P", drop_last_value, "P has 15 values, expected 16"),
    ("K_prev", lambda line: "", "no line for K_prev"),
], ids=["ctrl", "theta", "P", "missing"])
def test_refuses_params_with_wrong_count(example, key, transform, needle):
    _, folder, build = example
    assert build.returncode == 0, build.stderr
    bad = edit_params(folder, key, transform)
    proc = subprocess.run([str(folder / "control_loop"), str(bad), str(folder / "inputs.txt"),
                           str(folder / "bad_out.txt")], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2, proc.stderr
    size = sum(n for _, n in read_manifest(folder_of("phantom_omni"))["layouts"]["ctrl"])
    assert needle.format(size=size, size_1=size - 1) in proc.stderr


def test_refuses_missing_arguments(example):
    _, folder, _ = example
    proc = subprocess.run([str(folder / "control_loop"), "params.txt"], capture_output=True,
                          text=True, cwd=folder, timeout=60)
    assert proc.returncode == 2 and "usage:" in proc.stderr


def library_of(folder):
    """The library target the folder's CMakeLists.txt declares STATIC."""
    text = (folder / "CMakeLists.txt").read_text()
    (line,) = [x for x in text.splitlines() if x.startswith("add_library(")]
    name, kind, *sources = line[len("add_library("):-1].split()
    assert kind == "STATIC", line
    return name, sources


def assert_static_and_linked(folder, build, log):
    """A ``lib<target>.a`` archive in the build tree, and control_loop's link line uses it."""
    lib, sources = library_of(folder)
    archive = build / f"lib{lib}.a"
    assert archive.is_file(), sorted(p.name for p in build.iterdir())
    assert archive.read_bytes()[:8] == b"!<arch>\n"
    assert not list(build.glob(f"lib{lib}.so*")), "a shared library was built"
    link = [x for x in log.splitlines() if "-o control_loop" in x]
    assert link and f"lib{lib}.a" in link[-1], link
    compiles = [x for x in log.splitlines() if " -c " in x]
    generated = [s for s in sources if s.endswith(".c")]   # the step (and kernels.c, if any)
    assert len(compiles) == len(generated) + 2, compiles   # + the loop, the compare
    for line in compiles:                                  # the Makefile's strict flags
        assert all(flag in line.split() for flag in ("-std=c99", "-Wall", "-Wextra",
                                                     "-Werror")), line
    assert "warning" not in log.lower()
    return lib, sources


@needs_cmake
def test_cmake_builds_a_static_library_and_replays(example, tmp_path):
    law, folder, _ = example
    build = tmp_path / "build"
    log = cmake_build(folder, build)
    lib, sources = assert_static_and_linked(folder, build, log)
    assert lib == f"itogen_phantom_omni_{law}"
    # the step's file, and the kernels it shares with the model's other files
    assert sources == [f"control_{law}.c", "kernels.c", f"control_{law}.h", "kernels.h"]
    run = cmake("--build", build, "--target", "run")
    assert run.returncode == 0, run.stdout + run.stderr
    assert f"{SAMPLES} steps" in run.stdout + run.stderr
    assert not (folder / "build").exists()                 # out of source: the folder is untouched
    assert_outputs_equal_expected(law, build / "outputs.txt", folder / "expected.txt")
    (build / "outputs.txt").unlink()
    ctest = subprocess.run([str(Path(CMAKE).parent / "ctest"), "--output-on-failure"],
                           cwd=build, capture_output=True, text=True, timeout=300)
    assert ctest.returncode == 0 and re.search(r"replay \.+ +Passed", ctest.stdout), ctest.stdout
    assert re.search(r"compare \.+ +Passed", ctest.stdout), ctest.stdout
    assert_outputs_equal_expected(law, build / "outputs.txt", folder / "expected.txt")
    original = (folder / "expected.txt").read_text()
    try:                 # ctest fails when the outputs differ from expected.txt beyond 1e-12
        nudged(folder / "expected.txt", folder / "expected.txt", 1e-9)
        failing = subprocess.run([str(Path(CMAKE).parent / "ctest"), "--output-on-failure"],
                                 cwd=build, capture_output=True, text=True, timeout=300)
        target = cmake("--build", build, "--target", "run")
    finally:
        (folder / "expected.txt").write_text(original)
    assert failing.returncode != 0, failing.stdout
    assert re.search(r"compare \.+\*+Failed", failing.stdout), failing.stdout
    assert "column 2 is off by" in failing.stdout
    assert target.returncode != 0, target.stdout


@pytest.fixture(scope="module")
def urdf_example(tmp_path_factory):
    """A folder for the double pendulum URDF's fixed law and the model's generated folder
    (generated in a private cache)."""
    from itogen.runtime.core.scenario import scenario_and_model

    old = os.environ.get("ITOGEN_CACHE_DIR")
    os.environ["ITOGEN_CACHE_DIR"] = str(tmp_path_factory.mktemp("urdf-cache"))
    try:
        scenario, model = scenario_and_model(None, str(robot_urdf("double_pendulum")))
        yield write_c_example(tmp_path_factory.mktemp("c-urdf") / "example", law="fixed",
                              scenario=scenario, model=model, samples=100), model
    finally:
        if old is None:
            del os.environ["ITOGEN_CACHE_DIR"]
        else:
            os.environ["ITOGEN_CACHE_DIR"] = old


@needs_cmake
def test_cmake_builds_a_urdf_model(urdf_example, tmp_path):
    urdf_example, _ = urdf_example
    build = tmp_path / "build"
    lib, sources = assert_static_and_linked(urdf_example, build,
                                            cmake_build(urdf_example, build))
    assert lib == "itogen_2dof_planar_fixed"
    assert sources[0] in (urdf_example / "Makefile").read_text()   # the Makefile's {source}
    run = cmake("--build", build, "--target", "run")
    assert run.returncode == 0, run.stdout + run.stderr
    assert_outputs_equal_expected("fixed", build / "outputs.txt", urdf_example / "expected.txt",
                                  samples=100)


def _step_inputs(fn, seed):
    """Inputs of a control step a filter can take: small values, covariances (square
    inputs) 10⁻⁴ I; every port dense, column-major."""
    rng = np.random.default_rng(seed)
    args = []
    for i in range(fn.n_in()):
        r, c = fn.size1_in(i), fn.size2_in(i)
        args.append(1e-4 * np.eye(r) if r == c > 1 else rng.uniform(0.01, 0.1, (r, c)))
    return args


@needs_cmake
def test_two_robots_and_two_laws_in_one_program(urdf_example, tmp_path):
    """One program links four example folders by add_subdirectory — two robots (the Phantom,
    the double pendulum URDF), each with two laws whose files have the same names — and calls
    every step through its itogen_<model>_ symbol: each equals the step in Python to 1e-12.
    Before the prefix, two robots' control_step_fixed could not link into one program."""
    from itogen.runtime.core.loader import load, read_manifest
    from itogen.runtime.core.scenario import default_scenario

    urdf_example, urdf_model = urdf_example
    folders = {("phantom_omni", law): write_c_example(tmp_path / f"phantom_{law}", law=law,
                                                      samples=5)
               for law in ("fixed", "lyapunov")}
    folders[("pendulum", "fixed")] = urdf_example
    scenario = default_scenario(read_manifest(Path(urdf_model)), urdf_model)
    folders[("pendulum", "lyapunov")] = write_c_example(tmp_path / "pendulum_lyapunov",
                                                        law="lyapunov", scenario=scenario,
                                                        model=urdf_model, samples=5)
    models = {"phantom_omni": load("phantom_omni"), "pendulum": load(urdf_model)}
    project = tmp_path / "project"
    project.mkdir()
    lines, calls, targets, expected = [], [], [], []
    for k, ((robot, law), folder) in enumerate(folders.items()):
        gen = models[robot]
        fn = getattr(gen, f"control_step_{law}")
        symbol = gen.symbol(f"control_step_{law}")
        targets.append(f"itogen_{gen.name}_{law}")
        lines.append(f'add_subdirectory("{folder.as_posix()}" f{k})')
        args = _step_inputs(fn, k)
        expected.append([np.asarray(o).ravel(order="F") for o in fn.call(args)])
        values = [", ".join(f"{v:.17g}" for v in a.ravel(order="F")) for a in args]
        calls.append(f'#include "{folder.as_posix()}/control_{law}.h"\n'
                     + "".join(f"static const casadi_real in{k}_{i}[] = {{{v}}};\n"
                               for i, v in enumerate(values))
                     + f"static int run{k}(void) {{\n"
                     + f"  const casadi_real* arg[{symbol}_SZ_ARG] = {{"
                     + ", ".join(f"in{k}_{i}" for i in range(len(args))) + "};\n"
                     + f"  static casadi_real out[{fn.n_out()}][4096];\n"
                     + f"  casadi_real* res[{symbol}_SZ_RES];\n"
                     + f"  static casadi_int iw[{symbol}_SZ_IW + 1];\n"
                     + f"  static casadi_real w[{symbol}_SZ_W + 1];\n"
                     + f"  for (int j = 0; j < {fn.n_out()}; ++j) res[j] = out[j];\n"
                     + f"  if ({symbol}(arg, res, iw, w, 0)) return 1;\n"
                     + "".join(f'  for (int m = 0; m < {fn.nnz_out(j)}; ++m) '
                               f'printf("%.17g\\n", out[{j}][m]);\n'
                               for j in range(fn.n_out()))
                     + "  return 0;\n}\n")
    (project / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.13)\nproject(consumer LANGUAGES C)\n"
        + "\n".join(lines) + "\nadd_executable(consumer main.c)\n"
        f"target_link_libraries(consumer PRIVATE {' '.join(targets)})\n")
    (project / "main.c").write_text(
        "#include <stdio.h>\n" + "".join(calls) + "int main(void) {\n  return "
        + " || ".join(f"run{k}()" for k in range(len(calls))) + ";\n}\n")
    build = tmp_path / "build"
    log = cmake_build(project, build)
    assert all(f"lib{t}.a" in log for t in targets), targets
    assert not list(build.rglob("control_loop")), "the example loop is built at top level only"
    out = subprocess.run([str(build / "consumer")], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    got = np.array([float(v) for v in out.stdout.split()])
    want = np.concatenate([o for outs in expected for o in outs])
    assert got.shape == want.shape and np.all(np.isfinite(want))
    assert np.max(np.abs(got - want) / np.maximum(np.abs(want), 1e-300)) <= 1e-12


def test_refuses_work_larger_than_law_h(urdf_example, tmp_path):
    """Every buffer is sized by law.h; a step that needs more work than law.h says is refused
    before it runs, in both modes."""
    folder = tmp_path / "example"
    shutil.copytree(urdf_example[0], folder)
    law_h = folder / "law.h"
    sz_w = int(re.search(r"#define CONTROL_SZ_W (\d+)", law_h.read_text()).group(1))
    assert sz_w > 1
    law_h.write_text(law_h.read_text().replace(f"CONTROL_SZ_W {sz_w}", "CONTROL_SZ_W 1"))
    build = make(folder)
    assert build.returncode == 0, build.stdout + build.stderr
    for args in (["params.txt", "inputs.txt", "out.txt"],
                 ["--bench", "10", "params.txt", "inputs.txt"]):
        proc = subprocess.run([str(folder / "control_loop"), *args], capture_output=True,
                              text=True, cwd=folder, timeout=60)
        assert proc.returncode == 2 and "larger than law.h says" in proc.stderr, proc.stderr
    assert not (folder / "out.txt").exists()


@pytest.mark.slow
def test_seven_joints_replay(tmp_path):
    """A 7-joint arm (the xArm7): its ctrl vector (an n×n σ_w among others) is longer than any
    fixed buffer the loop once had (256 values), and the loop still replays Python's outputs."""
    from itogen.runtime.core.scenario import scenario_and_model

    old = os.environ.get("ITOGEN_CACHE_DIR")
    os.environ["ITOGEN_CACHE_DIR"] = str(tmp_path / "cache")
    try:
        scenario, model = scenario_and_model(None, str(robot_urdf("xarm7")))
        folder = write_c_example(tmp_path / "example", law="fixed", scenario=scenario,
                                 model=model, samples=50)
    finally:
        if old is None:
            del os.environ["ITOGEN_CACHE_DIR"]
        else:
            os.environ["ITOGEN_CACHE_DIR"] = old
    ctrl = (folder / "params.txt").read_text().splitlines()[0].split()
    assert ctrl[0] == "ctrl" and int(ctrl[1]) > 256
    build = make(folder)
    assert build.returncode == 0, build.stdout + build.stderr
    run = make(folder, "run")
    assert run.returncode == 0, run.stdout + run.stderr
    assert_outputs_equal_expected("fixed", folder / "outputs.txt", folder / "expected.txt",
                                  samples=50, n=7)
    bench = subprocess.run([str(folder / "control_loop"), "--bench", "100", "params.txt",
                            "inputs.txt"], capture_output=True, text=True, cwd=folder, timeout=300)
    assert bench.returncode == 0 and '"ns_per_step"' in bench.stdout, bench.stderr
