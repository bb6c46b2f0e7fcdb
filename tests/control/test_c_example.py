"""``itogen c-example``: the hand-written C loop builds strictly and replays Python's outputs."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest

from runtime.control.c_example import CFLAGS, write_c_example

pytestmark = pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None,
                                reason="needs cc and make")

STRICT = "-std=c99 -Wall -Wextra -Werror -O2"
SAMPLES = 300


def make(folder, *targets):
    """``make`` with the Makefile's own flags (CC, CFLAGS from the environment removed)."""
    env = {k: v for k, v in os.environ.items() if k not in ("CFLAGS", "CC", "MAKEFLAGS")}
    return subprocess.run(["make", "-C", str(folder), *targets], capture_output=True, text=True,
                          env=env, timeout=300)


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
    got, expected = read_rows(folder / "outputs.txt"), read_rows(folder / "expected.txt")
    n = 2
    assert expected.shape == (SAMPLES, 2 * n + n + 2 * n * n + 1)
    assert got.shape == expected.shape
    # Per column (x̂, τ, Kp, Kd entries, status), relative to the column's size.
    scale = np.maximum(np.abs(expected).max(axis=0), np.finfo(float).tiny)
    err = np.abs(got - expected).max(axis=0) / scale
    assert np.all(err <= 1e-12), f"{law}: worst relative error per column {err}"
    assert np.array_equal(got[:, -1], expected[:, -1]), "status flags differ"
    assert np.ptp(expected[:, 3 * n:-1], axis=0).max() > 0, "the gains of both laws vary"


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
    ("ctrl", drop_last_value, "ctrl has 30 values, expected 31"),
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
    assert needle in proc.stderr


def test_refuses_missing_arguments(example):
    _, folder, _ = example
    proc = subprocess.run([str(folder / "control_loop"), "params.txt"], capture_output=True,
                          text=True, cwd=folder, timeout=60)
    assert proc.returncode == 2 and "usage:" in proc.stderr
