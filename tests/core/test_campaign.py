"""Campaigns (runtime/core/campaign.py): the same items give bit-identical results whatever the
executor (in-process, local processes, a loopback Dask cluster), the chunk size or an
interruption and resumption; a checkpoint is never mixed with another campaign's.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import struct
import subprocess
import sys
import time
import uuid
from functools import partial
from pathlib import Path

import numpy as np
import pytest

import itogen
from itogen.runtime.control.simulate import metrics, run_seed, seed_task, simulate
from itogen.runtime.core import campaign
from itogen.runtime.core.campaign import run_campaign
from itogen.runtime.core.errors import ItogenError
from itogen.runtime.core.records import simulate_record
from itogen.runtime.core.scenario import load_scenario
from itogen.runtime.estimation.accuracy import monte_carlo
from itogen.runtime.estimation.estimate import estimate

ROOT = Path(__file__).resolve().parents[2]
SEEDS = list(range(3, 9))
#: The slow test campaign: 16 items in chunks of 2, so a kill lands between chunks.
ITEMS, CHUNK = list(range(16)), 2
TIMING_KEYS = {"wall_time_s", "samples_per_s"}


# -- tasks (module level: workers import them) ------------------------------------------------


def mixed_result(item: int, *, markers: str | None = None, delay: float = 0.0) -> dict:
    """Every kind of value a task may return, NaN included; leaves a marker file per call."""
    if markers is not None:
        Path(markers, f"{item}-{os.getpid()}-{uuid.uuid4().hex}").touch()
    time.sleep(delay)
    rng = np.random.default_rng(item)
    x = rng.standard_normal((2, 3))
    x[0, item % 3] = np.nan if item % 4 == 0 else x[0, item % 3]
    return {"x": x, "column": np.asfortranarray(x)[:, 1], "mean": float(x[1].mean()),
            "count": int(item) * 7, "odd": bool(item % 2), "scalar": np.float32(item / 3),
            "ints": np.arange(item, dtype=np.int16)}


def checkpointed_run(checkpoint: str, markers: str, *, delay: float, executor: str = "serial",
                     resume: bool = False) -> list:
    """The slow campaign as the interrupted subprocess and the resuming test run it."""
    return run_campaign(partial(mixed_result, markers=markers, delay=delay), ITEMS,
                        task_key="test-campaign mixed_result", chunk_size=CHUNK,
                        executor=executor, workers=2, checkpoint=checkpoint, resume=resume,
                        progress=False)


# -- helpers -----------------------------------------------------------------------------------


def assert_identical(got: list[dict], expected: list[dict]) -> None:
    """Same keys, types, dtypes, shapes and bits (NaN compares by its bits)."""
    assert len(got) == len(expected)
    for i, (a, b) in enumerate(zip(got, expected)):
        assert list(a) == list(b), i
        for key in a:
            u, v = a[key], b[key]
            assert type(u) is type(v), (i, key, type(u), type(v))
            if isinstance(u, np.ndarray | np.generic):
                assert (u.dtype, np.shape(u)) == (v.dtype, np.shape(v)), (i, key)
                assert np.asarray(u).tobytes() == np.asarray(v).tobytes(), (i, key)
            elif isinstance(u, float):
                assert struct.pack("d", u) == struct.pack("d", v), (i, key)
            else:
                assert u == v, (i, key)


def markers_by_item(folder: Path) -> dict[int, int]:
    counts: dict[int, int] = {}
    for path in folder.iterdir():
        item = int(path.name.split("-")[0])
        counts[item] = counts.get(item, 0) + 1
    return counts


def chunk_files(folder: Path) -> dict[str, tuple[int, bytes]]:
    """Finished chunks (not a write cut off by a kill, ``.tmp-*``): name → (mtime, bytes)."""
    return {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in folder.glob("*.npz")
            if not p.name.startswith(".")}


def scenario(duration=1.0):
    sc = load_scenario("test-a")
    sc.data["duration"] = duration
    return sc


def numbers(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in TIMING_KEYS}


def assert_user_error(proc, needle):
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr


@pytest.fixture(scope="module")
def gen():
    return itogen.load("phantom_omni")


@pytest.fixture(scope="module")
def reference(gen):
    """Per-seed metrics the pre-campaign way: a plain loop in this process."""
    sc, bit = scenario(), gen.manifest["layouts"]["status_bits"]["saturated"]
    return [metrics(run_seed(gen, sc, "lyapunov", seed), gen.n, bit) for seed in SEEDS]


@pytest.fixture(scope="module")
def dask_scheduler():
    """A loopback-only Dask cluster of two single-threaded worker processes."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  silence_logs=logging.ERROR) as cluster:
        yield cluster.scheduler_address


# -- bit-identical whatever the executor and chunking -----------------------------------------


@pytest.mark.parametrize("executor, chunk_size", [
    ("serial", 1), ("serial", 4), ("serial", len(SEEDS)), ("auto", None),
    ("processes", 1), ("processes", 4), ("processes", None)])
def test_seed_results_are_bit_identical(gen, reference, executor, chunk_size):
    task, key = seed_task(gen, scenario(), "lyapunov")
    got = run_campaign(task, SEEDS, task_key=key, executor=executor, chunk_size=chunk_size,
                       workers=2, progress=False)
    assert_identical(got, reference)


def test_auto_moves_a_long_campaign_to_processes(tmp_path, monkeypatch):
    """``auto`` runs the first chunk here and, when the rest is long, the rest on processes."""
    monkeypatch.setattr(campaign, "PARALLEL_MIN_SECONDS", 0.0)
    got = run_campaign(partial(mixed_result, markers=str(tmp_path)), ITEMS, chunk_size=CHUNK,
                       workers=2, progress=False)
    assert_identical(got, [mixed_result(item) for item in ITEMS])
    pids = {int(path.name.split("-")[1]) for path in tmp_path.iterdir()}
    here = {int(path.name.split("-")[0]) for path in tmp_path.iterdir()
            if int(path.name.split("-")[1]) == os.getpid()}
    assert here == set(ITEMS[:CHUNK]) and len(pids) >= 2   # this process and a worker


def test_progress_counts_chunks(monkeypatch, capsys):
    monkeypatch.setattr(campaign, "PROGRESS_AFTER_SECONDS", 0.0)
    run_campaign(mixed_result, ITEMS, chunk_size=3, executor="serial", label="demo")
    err = capsys.readouterr().err
    assert "demo" in err and "6/6" in err and "chunk 6" in err


@pytest.mark.parametrize("chunk_size", [1, 3, None])
def test_dask_cluster_gives_the_same_numbers(gen, reference, dask_scheduler, chunk_size):
    task, key = seed_task(gen, scenario(), "lyapunov")
    got = run_campaign(task, SEEDS, task_key=key, executor="dask", scheduler=dask_scheduler,
                       chunk_size=chunk_size, progress=False)
    assert_identical(got, reference)
    mixed = run_campaign(mixed_result, ITEMS, executor="dask", scheduler=dask_scheduler,
                         chunk_size=chunk_size, progress=False)
    assert_identical(mixed, [mixed_result(item) for item in ITEMS])


def test_simulate_summary_equals_the_serial_one(gen, reference, dask_scheduler):
    """simulate() by default, on processes and on Dask equals the per-seed loop bit for bit."""
    sc = scenario()
    runs = {executor: numbers(simulate(sc, "lyapunov", seeds=len(SEEDS), base_seed=SEEDS[0],
                                       progress=False, executor=executor, workers=2,
                                       chunk_size=2))
            for executor in ("serial", "processes", "auto")}
    runs["dask"] = numbers(simulate(sc, "lyapunov", seeds=len(SEEDS), base_seed=SEEDS[0],
                                    progress=False, executor="dask",
                                    scheduler=dask_scheduler))
    for key in ("rms_position", "rms_velocity", "rms_observer_position"):
        stack = np.array([m[key] for m in reference])
        assert runs["serial"][key] == {"mean": stack.mean(axis=0).tolist(),
                                       "std": stack.std(axis=0).tolist()}, key
    for executor, summary in runs.items():
        assert summary == runs["serial"], executor


def test_diverged_seeds_are_the_same_on_every_executor(dask_scheduler, tmp_path):
    """Seeds that diverge (a covariance that overflows; the thesis law) are plain results:
    where and why they diverged is the same serially, on processes, on Dask and resumed from
    a checkpoint."""
    sc = scenario(2.5)
    sc.data["sigma_w"] = 1e200
    for law, observer in (("lyapunov", None), ("thesis", None)):
        run = partial(simulate, sc, law, seeds=4, observer=observer, progress=False,
                      chunk_size=2)
        serial = numbers(run(executor="serial", checkpoint=tmp_path / law))
        assert serial["diverged"] == 4 and len(serial["diverged_runs"]) == 4
        for options in ({"executor": "serial", "checkpoint": tmp_path / law, "resume": True},
                        {"executor": "processes", "workers": 2},
                        {"executor": "dask", "scheduler": dask_scheduler}):
            assert numbers(run(**options)) == serial, options


def test_simulate_keeps_every_run(gen):
    sc = scenario(0.3)
    s = simulate(sc, "fixed", seeds=3, progress=False, keep_runs=True, executor="processes",
                 chunk_size=1, workers=2)
    for seed, run in enumerate(s["_runs"]):
        expected = run_seed(gen, sc, "fixed", seed)
        assert np.array_equal(run.x, expected.x) and np.array_equal(run.tau, expected.tau)


def test_monte_carlo_is_bit_identical(gen):
    sc = load_scenario("ch6", kind="ch6")
    seeds = [1000 + k for k in range(4)]
    records = [simulate_record(gen, sc, samples=2000, seed=seed) for seed in seeds]
    kappa = np.array([estimate(gen, r).kappa for r in records])
    results = {executor: monte_carlo(gen, sc, trials=4, samples=2000, progress=False,
                                     executor=executor, chunk_size=1, workers=2)
               for executor in ("serial", "processes")}
    assert kappa.tobytes() == results["serial"]["kappa"].tobytes()
    for key, value in results["serial"].items():
        other = results["processes"][key]
        assert np.asarray(value).tobytes() == np.asarray(other).tobytes(), key


# -- checkpoint and resume -------------------------------------------------------------------


def test_killed_campaign_resumes_losing_and_repeating_nothing(tmp_path):
    """SIGKILL a checkpointed campaign (a subprocess on two worker processes) after some
    chunks, resume it here: the results equal an uninterrupted run bit for bit, the chunks
    on disk are untouched and only the missing chunks' items run again."""
    ckpt, first, second = (tmp_path / name for name in ("ckpt", "first", "second"))
    first.mkdir(), second.mkdir()
    script = (f"import sys; sys.path.insert(0, {str(ROOT)!r}); "
              "from tests.core.test_campaign import checkpointed_run; "
              f"checkpointed_run({str(ckpt)!r}, {str(first)!r}, delay=0.25, "
              "executor='processes')")
    proc = subprocess.Popen([sys.executable, "-c", script], start_new_session=True,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while not ckpt.is_dir() or len(chunk_files(ckpt)) < 3:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no chunk written in 120 s"
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)   # the campaign and its worker processes
        proc.wait()
    on_disk = chunk_files(ckpt)
    n_chunks = len(ITEMS) // CHUNK
    assert 3 <= len(on_disk) < n_chunks, "the kill came too late to interrupt anything"

    resumed = checkpointed_run(str(ckpt), str(second), delay=0.0, resume=True)
    assert_identical(resumed, [mixed_result(item) for item in ITEMS])
    after = chunk_files(ckpt)
    assert len(after) == n_chunks
    assert {name: after[name] for name in on_disk} == on_disk   # not rewritten
    finished = {int(name.split("-")[1].split(".")[0]) for name in on_disk}
    missing = {item for item in ITEMS if item // CHUNK not in finished}
    assert markers_by_item(second) == dict.fromkeys(missing, 1)   # each missing item once
    assert not [p for p in ckpt.iterdir() if p.name.startswith(".tmp")]


def test_checkpoint_round_trip_is_exact(tmp_path):
    """A resumed campaign that is already complete computes nothing and returns exactly what
    the computed run returned (types included)."""
    computed = checkpointed_run(str(tmp_path / "c"), str(tmp_path), delay=0.0)
    for path in tmp_path.iterdir():
        if path.is_file():
            path.unlink()
    loaded = checkpointed_run(str(tmp_path / "c"), str(tmp_path), delay=0.0, resume=True)
    assert not [p for p in tmp_path.iterdir() if p.is_file()]   # no task ran
    assert_identical(loaded, computed)
    for path in (tmp_path / "c").glob("*.npz"):
        with np.load(path, allow_pickle=False) as z:   # plain arrays, no pickles
            assert all(z[name].dtype != object for name in z.files)
    manifest = json.loads((tmp_path / "c" / campaign.MANIFEST).read_text())
    assert manifest["chunk_size"] == CHUNK and manifest["items"] == len(ITEMS)


def test_resume_drops_cut_off_writes_and_recomputes_only_missing_chunks(tmp_path):
    ckpt, markers = tmp_path / "c", tmp_path / "m"
    markers.mkdir()
    checkpointed_run(str(ckpt), str(markers), delay=0.0)
    lost = sorted(chunk_files(ckpt))[3]
    (ckpt / lost).unlink()
    (ckpt / ".tmp-cutoff.npz").write_bytes(b"PK\x03\x04 half a zip")   # a kill mid-write
    for path in markers.iterdir():
        path.unlink()
    got = checkpointed_run(str(ckpt), str(markers), delay=0.0, resume=True)
    assert_identical(got, [mixed_result(item) for item in ITEMS])
    assert markers_by_item(markers) == dict.fromkeys(ITEMS[3 * CHUNK:4 * CHUNK], 1)
    assert sorted(p.name for p in ckpt.iterdir() if p.name.startswith(".")) == []


def test_resume_keeps_the_checkpoints_chunking(tmp_path, gen, reference):
    """Resuming with another worker count (so another default chunk size) still reuses the
    chunks: the checkpoint's chunk size wins."""
    task, key = seed_task(gen, scenario(), "lyapunov")
    run_campaign(task, SEEDS, task_key=key, executor="serial", checkpoint=tmp_path,
                 progress=False)
    written = chunk_files(tmp_path)
    got = run_campaign(task, SEEDS, task_key=key, executor="processes", workers=1,
                       checkpoint=tmp_path, resume=True, progress=False)
    assert_identical(got, reference)
    assert chunk_files(tmp_path) == written


def test_foreign_or_reused_checkpoint_is_refused(tmp_path):
    task = partial(mixed_result)
    run_campaign(task, ITEMS[:4], task_key="a", chunk_size=2, executor="serial",
                 checkpoint=tmp_path / "a", progress=False)
    with pytest.raises(ItogenError, match="different campaign"):
        run_campaign(task, ITEMS[:4], task_key="b", chunk_size=2, executor="serial",
                     checkpoint=tmp_path / "a", resume=True, progress=False)
    with pytest.raises(ItogenError, match="different campaign"):   # same task, other items
        run_campaign(task, ITEMS[:5], task_key="a", chunk_size=2, executor="serial",
                     checkpoint=tmp_path / "a", resume=True, progress=False)
    with pytest.raises(ItogenError, match="pass resume to continue it"):   # the parameter
        run_campaign(task, ITEMS[:4], task_key="a", chunk_size=2, executor="serial",
                     checkpoint=tmp_path / "a", progress=False)
    with pytest.raises(ItogenError, match="different campaign"):   # said first, not "resume"
        run_campaign(task, ITEMS[:4], task_key="b", chunk_size=2, executor="serial",
                     checkpoint=tmp_path / "a", progress=False)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(ItogenError, match="not empty"):
        run_campaign(task, ITEMS[:4], task_key="a", executor="serial",
                     checkpoint=tmp_path / "other", progress=False)
    (tmp_path / "empty").mkdir()
    got = run_campaign(task, ITEMS[:4], task_key="a", executor="serial",
                       checkpoint=tmp_path / "empty", resume=True, progress=False)
    assert_identical(got, [mixed_result(item) for item in ITEMS[:4]])


def test_bad_options_are_refused():
    with pytest.raises(ItogenError, match="^resume needs checkpoint DIR$"):
        run_campaign(mixed_result, ITEMS, resume=True)
    with pytest.raises(ItogenError, match="positive integer"):
        run_campaign(mixed_result, ITEMS, workers=0)
    with pytest.raises(ItogenError, match="positive integer"):
        run_campaign(mixed_result, ITEMS, chunk_size=0)
    with pytest.raises(ItogenError, match="unknown executor"):
        run_campaign(mixed_result, ITEMS, executor="threads")
    with pytest.raises(TypeError, match="numpy arrays and numbers"):
        run_campaign(lambda item: {"x": [item]}, ITEMS, executor="serial")


def test_missing_dask_is_one_line(monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    with pytest.raises(ItogenError, match=r"install itogen\[distributed\]"):
        run_campaign(mixed_result, ITEMS, executor="dask", workers=2)
