"""Progress on stderr (tqdm): what it shows, nesting, and silence when disabled."""

from __future__ import annotations

import io
import time

from itogen.runtime.core.checks import Check, run
from itogen.runtime.core.progress import Progress


def test_disabled_progress_writes_nothing():
    stream = io.StringIO()
    bar = Progress(3, "job", enabled=False, stream=stream, terminal=True)
    for _ in range(3):
        bar.step("x")
    assert stream.getvalue() == ""


def test_bar_names_the_running_step_and_finishes():
    stream = io.StringIO()
    bar = Progress(2, "reproduce", stream=stream, terminal=True)
    bar.running("chapter 6 estimation")
    assert "reproduce" in stream.getvalue() and "chapter 6 estimation" in stream.getvalue()
    bar.step()
    bar.step()
    assert "2/2" in stream.getvalue()


def test_inner_bar_is_nested_and_removed_when_done():
    with Progress(1, "outer", stream=io.StringIO(), terminal=True) as outer:
        inner = Progress(2, "inner", stream=io.StringIO(), terminal=True)
        assert inner.nested and not outer.nested
        inner.step()
        inner.step()                      # done: it closes itself
        with Progress(1, "next", stream=io.StringIO(), terminal=True) as after:
            assert after.nested           # under the outer bar only
    with Progress(1, "later", stream=io.StringIO(), terminal=True) as later:
        assert not later.nested


def test_done_can_start_part_way():
    stream = io.StringIO()
    with Progress(4, "resumed", stream=stream, terminal=True) as bar:
        bar.done = 3
        assert bar.done == 3
        bar.step()
    assert "4/4" in stream.getvalue()


def test_a_delayed_bar_that_drew_ends_at_its_total():
    """A job that drew its bar ("0/2") and then finished its steps quickly ends at "2/2", and a
    job shorter than the delay draws nothing."""
    stream = io.StringIO()
    with Progress(2, "campaign", min_seconds=0.05, stream=stream, terminal=True) as bar:
        bar.done = 0                     # as run_campaign does before the first chunk
        assert stream.getvalue() == ""   # younger than the delay: nothing yet
        time.sleep(0.1)
        bar.running("chunk 1")
        assert "0/2" in stream.getvalue()
        bar.step()
        bar.step()
    assert "2/2" in stream.getvalue().rstrip().rsplit("\r", 1)[-1]   # the last drawn state
    quiet = io.StringIO()
    with Progress(2, "short", min_seconds=5.0, stream=quiet, terminal=True) as bar:
        bar.done = 0
        bar.running("chunk 1")
        bar.step()
        bar.step()
    assert quiet.getvalue() == ""


def test_in_a_log_it_writes_plain_lines_at_start_and_end(monkeypatch):
    """stderr not a terminal (a CI log, a pipe): no carriage return, no cursor move, no bar;
    a line when the job starts, none more within LOG_SECONDS, one at the end."""
    import itogen.runtime.core.progress as progress

    stream = io.StringIO()                        # not a terminal
    with Progress(50, "simulate test-a", stream=stream) as bar:
        assert not bar.terminal
        for k in range(50):
            bar.step(f"chunk {k + 1}")
    lines = stream.getvalue().splitlines()
    assert "\r" not in stream.getvalue() and "\x1b" not in stream.getvalue()
    assert len(lines) == 2, lines
    assert lines[0].startswith("simulate test-a:   2% 1/50 [") and lines[0].endswith("chunk 1")
    assert lines[1].startswith("simulate test-a: 100% 50/50 [") and "chunk 50" in lines[1]
    monkeypatch.setattr(progress, "LOG_SECONDS", 0.0)   # a long job: a line per step
    stream = io.StringIO()
    with Progress(3, "long", stream=stream) as bar:
        for _ in range(3):
            bar.step()
    assert [line.split(" [")[0] for line in stream.getvalue().splitlines()] == [
        "long:  33% 1/3", "long:  67% 2/3", "long: 100% 3/3"]


def test_in_a_log_a_job_shorter_than_its_delay_writes_nothing():
    stream = io.StringIO()
    with Progress(2, "short", min_seconds=5.0, stream=stream) as bar:
        bar.step()
        bar.step()
    assert stream.getvalue() == ""


def test_checks_are_timed_and_a_raising_check_fails():
    def check_a():
        return Check("a", True, 0.0, 1.0, "")

    def check_b():
        raise RuntimeError("boom")

    lines = []
    results = run([check_a, check_b], lines.append, bar=True)
    assert [r.passed for r in results] == [True, False]
    assert "raised RuntimeError: boom" in results[1].detail
    assert all(r.seconds >= 0 for r in results)
    assert lines == ["[1/2] a: ok", "[2/2] check_b: FAILED"]
