"""Campaign options on the command line: a local Dask cluster and local processes give the
serial numbers, a checkpointed Monte Carlo resumes, bad options are one line."""

from __future__ import annotations

import json
import socket

import pytest

from tests.core.test_campaign import assert_user_error, numbers
from tests.helpers import run_itogen


def test_cli_on_a_local_dask_cluster_equals_serial(tmp_path):
    pytest.importorskip("distributed")
    args = ("simulate", "--scenario", "test-a", "--law", "fixed", "--seeds", 4, "--json")
    procs = {name: run_itogen(*args, *extra, cwd=tmp_path)
             for name, extra in (("serial", ("--executor", "serial")),
                                 ("dask", ("--workers", 2)),
                                 ("processes", ("--executor", "processes")))}
    out = {}
    for name, proc in procs.items():
        assert proc.returncode == 0, (name, proc.stderr)
        out[name] = numbers(json.loads(proc.stdout))
    assert out["dask"] == out["serial"] and out["processes"] == out["serial"]


def test_cli_checkpointed_estimate_trials_resume(tmp_path):
    args = ("estimate", "--scenario", "ch6", "--samples", 2000, "--trials", 3, "--json",
            "--checkpoint", tmp_path / "ckpt")
    first = run_itogen(*args, "--executor", "serial", cwd=tmp_path)
    again = run_itogen(*args, "--resume", cwd=tmp_path)
    assert first.returncode == 0 and again.returncode == 0, first.stderr + again.stderr
    assert json.loads(first.stdout) == json.loads(again.stdout)


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("extra, needle", [
    (("--resume",), "--resume needs --checkpoint"),
    (("--workers", 0), "--workers: must be a positive integer"),
    (("--executor", "serial", "--workers", 2), "--executor does not combine"),
    (("--scheduler", "tcp://127.0.0.1:PORT"), "cannot reach the Dask scheduler"),
], ids=["resume", "workers0", "conflict", "unreachable"])
def test_cli_bad_campaign_options_are_one_line(tmp_path, extra, needle):
    if "tcp://127.0.0.1:PORT" in extra:
        pytest.importorskip("distributed")
        extra = ("--scheduler", f"tcp://127.0.0.1:{_closed_port()}")
    proc = run_itogen("simulate", "--scenario", "test-a", "--seeds", 2, *extra, cwd=tmp_path)
    assert_user_error(proc, needle)


def test_cli_estimate_campaign_options_need_trials(tmp_path):
    proc = run_itogen("estimate", "--scenario", "ch6", "--checkpoint", tmp_path / "c", cwd=tmp_path)
    assert_user_error(proc, "apply to --trials")
