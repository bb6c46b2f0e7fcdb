"""One compile per library across processes: two processes on a cold cache compile it once
(the second waits on the first's file lock, then finds the library), and a build folder left by
a process killed while compiling is removed by the next compile. (Without the file lock the
first test fails: both processes compile every source.)"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FOLDER = ROOT / "generated" / "planar_arm_2"
HAVE_CC = shutil.which(os.environ.get("CC", "cc")) is not None

COMPILE = """
import sys
from pathlib import Path
from itogen.runtime.core.compile import compile_library
from itogen.runtime.core.loader import read_manifest
folder = Path(sys.argv[1])
groups = sys.argv[2:] or None
print(compile_library(folder, read_manifest(folder), groups, show=False))
"""


@pytest.fixture
def logging_cc(tmp_path):
    """A C compiler that logs each call and takes half a second more over each object, so
    that two processes started together are compiling at the same time."""
    log, cc = tmp_path / "cc.log", tmp_path / "cc"
    real = shutil.which(os.environ.get("CC", "cc"))
    cc.write_text(f'#!/bin/sh\necho "$@" >> "{log}"\n'
                  f'case " $* " in *" -c "*) sleep 0.5;; esac\nexec "{real}" "$@"\n')
    cc.chmod(0o755)
    return cc, log


def _env(tmp_path, cc):
    return {**os.environ, "CC": str(cc), "ITOGEN_CACHE_DIR": str(tmp_path / "cache"),
            "PYTHONPATH": str(ROOT)}


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_two_processes_on_a_cold_cache_compile_once(tmp_path, logging_cc):
    cc, log = logging_cc
    procs = [subprocess.Popen([sys.executable, "-c", COMPILE, str(FOLDER)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=_env(tmp_path, cc)) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err for _, err in outs]
    paths = {out.strip() for out, _ in outs}
    assert len(paths) == 1 and Path(paths.pop()).is_file()
    manifest = json.loads((FOLDER / "manifest.json").read_text())
    lazy = set(manifest.get("lazy_groups", []))
    sources = [f for f in manifest["files"] if f.endswith(".c") and f[:-2] not in lazy]
    # Each process probes the compiler's flags (-march=native …) once each, from stdin ("-").
    compiles = [line for line in log.read_text().splitlines()
                if " -c " in f" {line} " and not line.endswith(" -")]
    assert len(compiles) == len(sources), compiles              # once, not twice
    assert sum(" -shared " in f" {line} " for line in log.read_text().splitlines()) == 1


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_a_killed_compiles_build_folder_is_removed_by_the_next(tmp_path):
    env = _env(tmp_path, shutil.which(os.environ.get("CC", "cc")))
    one = [sys.executable, "-c", COMPILE, str(FOLDER), "dynamics"]     # one file: quick
    run = subprocess.run(one, capture_output=True, text=True, env=env, timeout=600)
    assert run.returncode == 0, run.stderr
    library = Path(run.stdout.strip())
    stale = library.parent / f".{library.name}.build-killed"
    stale.mkdir()
    (stale / "half.o").write_bytes(b"\0" * 10)
    library.unlink()                              # as if the killed process never finished
    again = subprocess.run(one, capture_output=True, text=True, env=env, timeout=600)
    assert again.returncode == 0, again.stderr
    assert library.is_file() and not stale.exists()
    assert not list(library.parent.glob(f".{library.name}.build-*"))
