"""A small progress display on stderr: a bar on a terminal, one line per step otherwise."""

from __future__ import annotations

import sys
import time


class Progress:
    """Count steps of a long job and show them on stderr.

    Parameters
    ----------
    total : int
        Number of steps.
    label : str
        What is being done, shown before the bar.
    enabled : bool
        False silences it (``--json`` output stays clean either way: this writes to stderr).
    min_seconds : float
        Stay quiet until the job has run this long (short jobs print nothing).
    """

    def __init__(self, total: int, label: str, *, enabled: bool = True,
                 min_seconds: float = 0.0, stream=None):
        self.total, self.label, self.enabled = max(total, 1), label, enabled
        self.min_seconds = min_seconds
        self.stream = stream or sys.stderr
        self.done = 0
        self.start = time.perf_counter()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def step(self, message: str = "") -> None:
        """Mark one step done."""
        self.done += 1
        elapsed = time.perf_counter() - self.start
        if not self.enabled or elapsed < self.min_seconds:
            return
        if self.tty:
            width = 24
            filled = int(width * self.done / self.total)
            bar = "#" * filled + "-" * (width - filled)
            end = "\n" if self.done >= self.total else ""
            self.stream.write(f"\r{self.label} [{bar}] {self.done}/{self.total} "
                              f"{elapsed:5.1f}s {message[:40]:<40}{end}")
        else:
            self.stream.write(f"{self.label} [{self.done}/{self.total}] {elapsed:.1f}s "
                              f"{message}\n")
        self.stream.flush()
