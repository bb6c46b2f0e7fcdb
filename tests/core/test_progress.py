"""Progress on stderr (tqdm): what it shows, nesting, and silence when disabled."""

from __future__ import annotations

import io
import time

from itogen.runtime.core.checks import Check, run
from itogen.runtime.core.progress import Progress


def test_disabled_progress_writes_nothing():
    stream = io.StringIO()
    bar = Progress(3, "job", enabled=False, stream=stream)
    for _ in range(3):
        bar.step("x")
    assert stream.getvalue() == ""


def test_bar_names_the_running_step_and_finishes():
    stream = io.StringIO()
    bar = Progress(2, "reproduce", stream=stream)
    bar.running("chapter 6 estimation")
    assert "reproduce" in stream.getvalue() and "chapter 6 estimation" in stream.getvalue()
    bar.step()
    bar.step()
    assert "2/2" in stream.getvalue()


def test_inner_bar_is_nested_and_removed_when_done():
    with Progress(1, "outer", stream=io.StringIO()) as outer:
        inner = Progress(2, "inner", stream=io.StringIO())
        assert inner.nested and not outer.nested
        inner.step()
        inner.step()                      # done: it closes itself
        with Progress(1, "next", stream=io.StringIO()) as after:
            assert after.nested           # under the outer bar only
    with Progress(1, "later", stream=io.StringIO()) as later:
        assert not later.nested


def test_done_can_start_part_way():
    stream = io.StringIO()
    with Progress(4, "resumed", stream=stream) as bar:
        bar.done = 3
        assert bar.done == 3
        bar.step()
    assert "4/4" in stream.getvalue()


def test_a_delayed_bar_that_drew_ends_at_its_total_in_a_log():
    """A job that drew its bar ("0/2") and then finished its steps quickly: a log, where lines
    are not redrawn, ends at "2/2", and a job shorter than the delay draws nothing."""
    stream = io.StringIO()
    with Progress(2, "campaign", min_seconds=0.05, stream=stream) as bar:
        bar.done = 0                     # as run_campaign does before the first chunk
        assert stream.getvalue() == ""   # younger than the delay: nothing yet
        time.sleep(0.1)
        bar.running("chunk 1")
        assert "0/2" in stream.getvalue()
        bar.step()
        bar.step()
    assert "2/2" in stream.getvalue().rstrip().rsplit("\r", 1)[-1]   # the last drawn state
    quiet = io.StringIO()
    with Progress(2, "short", min_seconds=5.0, stream=quiet) as bar:
        bar.done = 0
        bar.running("chunk 1")
        bar.step()
        bar.step()
    assert quiet.getvalue() == ""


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
