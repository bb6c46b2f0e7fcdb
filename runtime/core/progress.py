"""Progress on stderr: a bar drawn by tqdm on a terminal, plain lines in a log.

A :class:`Progress` created while another one is open is drawn under it and removed when it
finishes, so a long job shows which step runs (the outer bar) and what inside it (the inner
bar: which check, which Monte Carlo chunk, which file compiles). Where stderr is not a terminal
(a log, a pipe, CI) nothing is redrawn: a line at the start, one at most every
:data:`LOG_SECONDS`, one at the end, with no carriage returns or cursor moves. ``--json``
output stays clean either way: everything goes to stderr.
"""

from __future__ import annotations

import sys
import time

from tqdm import tqdm

#: In a log, a job's progress is written at most this often [s] (and at its start and end).
LOG_SECONDS = 10.0
#: What a log line shows: the bar's fields without the bar.
LOG_FORMAT = "{desc}: {percentage:3.0f}% {n_fmt}/{total_fmt} [{elapsed}<{remaining}]{postfix}"

_open: list[Progress] = []


def is_terminal(stream) -> bool:
    """Whether ``stream`` is a terminal, where a bar can be redrawn in place."""
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty())


class Progress:
    """Count the steps of a long job and show them.

    Parameters
    ----------
    total : int
        Number of steps.
    label : str
        What is being done, shown before the bar.
    enabled : bool
        False silences it.
    min_seconds : float
        Stay quiet until the job has run this long (short jobs print nothing).
    stream : file, optional
        Where it is shown (default: stderr).
    terminal : bool, optional
        Draw a bar (True) or write log lines (False); default: whether ``stream`` is a
        terminal.
    """

    def __init__(self, total: int, label: str, *, enabled: bool = True,
                 min_seconds: float = 0.0, stream=None, terminal: bool | None = None):
        stream = stream or sys.stderr
        self.total, self.label, self.enabled = max(total, 1), label, enabled
        self.terminal = is_terminal(stream) if terminal is None else terminal
        self._done = 0                       # counted here: a disabled tqdm does not count
        self._postfix = ""
        self._stream, self._delay = stream, min_seconds
        self._start, self._logged, self._logged_state = time.monotonic(), None, None
        self.nested = any(other.enabled and other.terminal for other in _open)  # drawn ones
        self.bar = tqdm(total=self.total, desc=label, disable=not (enabled and self.terminal),
                        delay=min_seconds, file=stream, leave=not self.nested,
                        dynamic_ncols=True, mininterval=0.2,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| "
                        "{n_fmt}/{total_fmt} [{elapsed}<{remaining}]{postfix}")
        _open.append(self)

    @property
    def done(self) -> int:
        return self._done

    @done.setter
    def done(self, value: int) -> None:      # steps already done (e.g. resumed from a checkpoint)
        self._done = value
        self.bar.n = value
        self._refresh()

    def remaining(self, count: int) -> None:
        """``count`` more steps follow those done (the total is known only as the job goes)."""
        self.total = self._done + max(count, 1)
        self.bar.total = self.total
        self._refresh()

    def running(self, message: str) -> None:
        """Name what is running now (shown after the bar until the next call)."""
        self._postfix = message[:60]
        self.bar.set_postfix_str(self._postfix, refresh=False)
        self._refresh()

    def _refresh(self) -> None:
        """Redraw now, unless the job is younger than ``min_seconds``. tqdm's own refresh
        ignores that delay and does not record that it drew, so its close would not draw the
        final count: a log kept "0/2" of a job that finished."""
        if not self.terminal:
            self._log()
            return
        bar = self.bar
        if bar.disable or bar._time() - bar.start_t < bar.delay:
            return
        bar.refresh()
        bar.last_print_t, bar.last_print_n = bar._time(), bar.n

    def _log(self, *, final: bool = False) -> None:
        """A log line: the first once the job is older than ``min_seconds``, then at most every
        :data:`LOG_SECONDS`, and the last at the end of a job that wrote any."""
        now = time.monotonic()
        if not self.enabled or now - self._start < self._delay:
            return
        if not final and self._logged is not None and now - self._logged < LOG_SECONDS:
            return
        if final and self._logged_state == (self._done, self._postfix):
            return                           # the last line written says it already
        line = tqdm.format_meter(self._done, self.total, now - self._start, prefix=self.label,
                                 bar_format=LOG_FORMAT, postfix=self._postfix or None)
        self._stream.write(line + "\n")
        self._stream.flush()
        self._logged, self._logged_state = now, (self._done, self._postfix)

    def step(self, message: str = "") -> None:
        """Mark one step done; ``message`` names the next one (or what just finished)."""
        self._done += 1
        if message:
            self._postfix = message[:60]
            self.bar.set_postfix_str(self._postfix, refresh=False)
        self.bar.update(1)
        if not self.terminal:
            self._log()
        if self._done >= self.total:
            self.close()

    def close(self) -> None:
        if self in _open:
            _open.remove(self)
            self.bar.close()
            if not self.terminal and self._logged is not None:
                self._log(final=True)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
