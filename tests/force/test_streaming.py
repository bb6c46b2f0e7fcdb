"""The force observer fed one sample at a time (``itogen.force_observer``) and its C program
(``itogen c-example --force``): both equal ``itogen force``'s online columns of the same record,
at the levels that run estimated."""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

import itogen
from itogen.runtime.core.errors import ItogenError
from itogen.runtime.force.record import ForceRecord, write_force_record
from itogen.runtime.force.run import run_force, write_outputs
from tests.control.test_c_example import CMAKE, clean_env, cmake, make, needs_cmake
from tests.helpers import robot_urdf
from tests.symbolic.force_records import stepped_record

PENDULUM = robot_urdf("double_pendulum")
JOINTS = ["joint1", "joint2"]
needs_cc = pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None,
                              reason="needs cc and make")


@pytest.fixture(scope="module")
def forced(tmp_path_factory):
    """A stepped record with encoder noise, and ``itogen force`` over it: (record path, the
    result, its --out folder, the model's folder)."""
    from itogen.runtime.core.urdf import generated_for_urdf

    _, t, q, _, tau, ext = stepped_record(duration=0.8)
    z = q + 1e-4 * np.random.default_rng(5).standard_normal(q.shape)
    folder = tmp_path_factory.mktemp("streaming")
    path = write_force_record(folder / "rec.csv",
                              ForceRecord(t=t, q=z, tau=tau, dt=1e-3, tau_ext=ext), JOINTS)
    model = generated_for_urdf(PENDULUM, quiet=True)
    result = run_force(str(model), path, lag=0.02)
    write_outputs(result, folder / "out")
    return path, result, folder / "out", model


def _stream(obs, path):
    with open(path, newline="") as f:
        rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
    found = [obs.step(r["t"], [r["q_1"], r["q_2"]], [r["tau_1"], r["tau_2"]]) for r in rows]
    lag = sum(e is None for e in found)
    return lag, [e for e in found if e is not None] + obs.finish()


@pytest.mark.parametrize("engine", ["c", "python"])
def test_the_stream_is_the_online_columns(forced, engine):
    path, result, out, _ = forced
    obs = itogen.force_observer(PENDULUM, levels=out / "force.json", engine=engine)
    assert obs.engine == engine
    held, found = _stream(obs, path)
    tau, sigma = result.series["online"]
    assert held == obs.lag == 20
    assert [e.sample for e in found] == list(range(len(tau)))
    np.testing.assert_allclose([e.t for e in found], result.series["t"], rtol=0, atol=0)
    np.testing.assert_allclose([e.tau_ext for e in found], tau, rtol=0, atol=1e-10)
    np.testing.assert_allclose([e.sigma for e in found], sigma, rtol=1e-9, atol=0)
    assert [e.contact for e in found] == list(result.series["contact"])
    assert sum(e.contact for e in found) > 100                      # the step is found
    held_again, again = _stream(obs, path)                          # finish() reset it
    assert held_again == held
    np.testing.assert_array_equal([e.tau_ext for e in again], [e.tau_ext for e in found])


def test_lag_zero_is_the_filters_estimate_with_its_floor(forced):
    path, result, out, model = forced
    obs = itogen.force_observer(str(model), levels=result.as_dict(), lag="0")
    held, found = _stream(obs, path)
    tau, sigma = result.series["ekf"]
    assert held == 0
    np.testing.assert_allclose([e.tau_ext for e in found], tau, rtol=0, atol=1e-10)
    np.testing.assert_allclose([e.sigma for e in found], sigma, rtol=1e-9, atol=0)


@pytest.mark.parametrize("engine", ["c", "python"])
def test_a_lost_encoder_reading_only_propagates(forced, engine):
    """A NaN encoder sample (a reading lost on the bus; a record file refuses it): the EKF skips
    its update, and the lagged estimates are the backward recursion's over the same run."""
    from itogen.runtime.core.loader import load
    from itogen.runtime.force.levels import observer_settings
    from itogen.runtime.force.online import online_columns
    from itogen.runtime.force.record import read_force_record

    path, result, _, model = forced
    rec = read_force_record(path, JOINTS)
    q = rec.q.copy()
    q[300:303, 1] = np.nan
    settings = observer_settings(result.as_dict(), JOINTS)
    tau, sigma, contact = online_columns(load(str(model)), ForceRecord(
        t=rec.t, q=q, tau=rec.tau, dt=rec.dt), settings)
    obs = itogen.force_observer(str(model), levels=result.as_dict(), engine=engine)
    found = [obs.step(t, z, u) for t, z, u in zip(rec.t, q, rec.tau)]
    found = [e for e in found if e is not None] + obs.finish()
    np.testing.assert_allclose([e.tau_ext for e in found], tau, rtol=0, atol=1e-10)
    np.testing.assert_allclose([e.sigma for e in found], sigma, rtol=1e-9, atol=0)
    assert [e.contact for e in found] == list(contact)
    assert not np.allclose(tau, result.series["online"][0], atol=1e-6)   # it did change


def test_levels_that_do_not_fit_are_refused(forced, tmp_path):
    _, result, out, _ = forced
    cases = {"missing.json": ("not a file", None), "bad.json": ("not JSON", "{"),
             "other.json": ("no dt", json.dumps({"joints": JOINTS}))}
    for name, (needle, text) in cases.items():
        if text is not None:
            (tmp_path / name).write_text(text)
        with pytest.raises(ItogenError, match=needle):
            itogen.force_observer(PENDULUM, levels=tmp_path / name)
    wrong = {**result.as_dict(), "joints": ["a", "b"]}
    with pytest.raises(ItogenError, match="joints a, b, not this model's joint1, joint2"):
        itogen.force_observer(PENDULUM, levels=wrong)
    with pytest.raises(ItogenError, match="duration"):
        itogen.force_observer(PENDULUM, levels=result.as_dict(), lag="soon")


@pytest.fixture(scope="module")
def example(forced, tmp_path_factory):
    """``itogen c-example --force`` over the record, built by ``make``."""
    from itogen.runtime.force.c_example import write_force_example

    path, _, out, model = forced
    folder = write_force_example(tmp_path_factory.mktemp("force-c") / "example", model=model,
                                 levels=out / "force.json", data=path)
    build = make(folder, "force_observer", "compare_force")
    assert build.returncode == 0, build.stdout + build.stderr
    assert "warning" not in (build.stdout + build.stderr).lower()
    return folder


@needs_cc
def test_the_c_program_writes_the_online_columns(example, forced):
    _, result, out, _ = forced
    run = subprocess.run([str(example / "force_observer"), str(example / "record.csv")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    # the times themselves are the bench's (a loaded machine overruns): here only that they are
    assert re.search(r"lag 20: [0-9.]+ us per step \(max [0-9.]+\), \d+ overruns of the 1 kHz "
                     r"period", run.stderr), run.stderr
    rows = list(csv.reader(run.stdout.splitlines()))
    header, values = rows[0], np.array(rows[1:], float)
    with open(out / "force.csv", newline="") as f:
        python = list(csv.reader(f))
    names = ["t"] + [c for c in python[0] if c.startswith("online_")] + ["contact"]
    assert header == names
    column = {c: k for k, c in enumerate(python[0])}
    expected = np.array([[float(r[column[c]]) for c in names] for r in python[1:]])
    # force.csv keeps 10 significant digits: the C equals the series themselves closer
    tau, sigma = result.series["online"]
    np.testing.assert_allclose(values[:, 1:-1:2], tau, rtol=0, atol=1e-10)
    np.testing.assert_allclose(values[:, 2:-1:2], sigma, rtol=1e-9, atol=0)
    np.testing.assert_allclose(values[:, :-1], expected[:, :-1], rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(values[:, -1], expected[:, -1])


@needs_cc
def test_make_check_passes_and_fails_on_a_tampered_value(example, tmp_path):
    check = make(example, "check")
    assert check.returncode == 0, check.stdout + check.stderr
    assert "agree to" in check.stdout
    tampered = tmp_path / "tampered"
    shutil.copytree(example, tampered)
    lines = (tampered / "expected.csv").read_text().splitlines()
    cells = lines[400].split(",")
    cells[3] = repr(float(cells[3]) + 2e-6)                      # online_tau_2, 2 µN·m off
    lines[400] = ",".join(cells)
    (tampered / "expected.csv").write_text("\n".join(lines) + "\n")
    failed = make(tampered, "check")
    assert failed.returncode != 0
    assert "online_tau_2 differs by 2e-06 at row 400" in failed.stderr, failed.stderr


@pytest.mark.skipif(shutil.which("cc") is None, reason="needs cc")
@pytest.mark.parametrize("arch", [[], ["-march=x86-64"]], ids=["no-march", "sse2"])
def test_the_hand_written_c_compiles_strictly_without_the_native_flags(arch, tmp_path):
    """The Makefile drops -march=native where the compiler refuses it: force_imm.c's vector
    tiles must then still build under -Werror (a vector passed to a function without AVX
    is an ABI warning, which once broke exactly that build)."""
    from pathlib import Path

    import itogen.runtime
    from itogen.runtime.force.c_example import CFLAGS, takes

    if arch and not takes("cc", arch):
        pytest.skip("cc takes no -march=x86-64 here")
    sources = Path(itogen.runtime.__file__).resolve().parent / "c"
    for name in ("force_imm.c", "force_stream.c"):
        proc = subprocess.run(["cc", *CFLAGS.split(), *arch, "-c", str(sources / name), "-o",
                               str(tmp_path / f"{name}.o")], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr


@needs_cc
def test_the_c_program_refuses_a_record_without_its_columns(example, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,q_1,tau_1,tau_2\n0,0,0,0\n")
    run = subprocess.run([str(example / "force_observer"), str(bad)], capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 2
    assert run.stderr.count("\n") == 1 and "no column q for joint 2 (joint2)" in run.stderr


@needs_cc
@needs_cmake
def test_ctest_compares_the_c_program_with_python(example, tmp_path):
    build = tmp_path / "build"
    conf = cmake("-S", example, "-B", build, "-DCMAKE_BUILD_TYPE=Release")
    assert conf.returncode == 0, conf.stdout + conf.stderr
    done = cmake("--build", build)
    assert done.returncode == 0, done.stdout + done.stderr
    ctest = subprocess.run([str(CMAKE).replace("cmake", "ctest"), "--output-on-failure"],
                           cwd=build, capture_output=True, text=True, env=clean_env(),
                           timeout=300)
    assert ctest.returncode == 0, ctest.stdout + ctest.stderr
    assert "100% tests passed" in ctest.stdout


def test_the_dead_zone_is_the_batch_tests_in_both_engines(forced):
    """A friction dead zone in the levels: both engines test τ̂ beyond it, as the batch does
    (online_columns), and fewer samples are contact than without it."""
    from itogen.runtime.core.loader import load
    from itogen.runtime.force.bands import beyond
    from itogen.runtime.force.levels import observer_settings
    from itogen.runtime.force.online import online_columns
    from itogen.runtime.force.record import read_force_record

    path, result, _, model = forced
    document = result.as_dict()
    document["contact"]["dead_zone"] = [0.25, 0.1]
    gen = load(str(model))
    settings = observer_settings(document, JOINTS)
    tau, sigma, contact = online_columns(gen, read_force_record(path, JOINTS), settings)
    assert 0 < contact.sum() < result.series["contact"].sum()
    np.testing.assert_array_equal(beyond(np.array([[0.3, -0.05], [-0.1, -0.4]]), [0.25, 0.1]),
                                  [[0.3 - 0.25, 0.0], [0.0, -0.4 + 0.1]])
    for engine in ("c", "python"):
        obs = itogen.force_observer(PENDULUM, levels=document, engine=engine)
        _, found = _stream(obs, path)
        assert [e.contact for e in found] == list(contact), engine
        np.testing.assert_allclose([e.tau_ext for e in found], tau, rtol=0, atol=1e-10)
