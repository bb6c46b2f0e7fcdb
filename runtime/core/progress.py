"""Progress on stderr, drawn by tqdm: a bar on a terminal, periodic lines in a log.

A :class:`Progress` created while another one is open is drawn under it and removed when it
finishes, so a long job shows which step runs (the outer bar) and what inside it (the inner
bar: which check, which Monte Carlo chunk, which file compiles). ``--json`` output stays clean
either way: everything goes to stderr.
"""

from __future__ import annotations

import sys

from tqdm import tqdm

_open: list[Progress] = []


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
    """

    def __init__(self, total: int, label: str, *, enabled: bool = True,
                 min_seconds: float = 0.0, stream=None):
        self.total, self.label = max(total, 1), label
        self._done = 0                       # counted here: a disabled tqdm does not count
        self.nested = any(not other.bar.disable for other in _open)   # drawn ones only
        self.bar = tqdm(total=self.total, desc=label, disable=not enabled, delay=min_seconds,
                        file=stream or sys.stderr, leave=not self.nested, dynamic_ncols=True,
                        mininterval=0.2, bar_format="{desc}: {percentage:3.0f}%|{bar}| "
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
        self.bar.set_postfix_str(message[:60], refresh=False)
        self._refresh()

    def _refresh(self) -> None:
        """Redraw now, unless the job is younger than ``min_seconds``. tqdm's own refresh
        ignores that delay and does not record that it drew, so its close would not draw the
        final count: a log kept "0/2" of a job that finished."""
        bar = self.bar
        if bar.disable or bar._time() - bar.start_t < bar.delay:
            return
        bar.refresh()
        bar.last_print_t, bar.last_print_n = bar._time(), bar.n

    def step(self, message: str = "") -> None:
        """Mark one step done; ``message`` names the next one (or what just finished)."""
        self._done += 1
        if message:
            self.bar.set_postfix_str(message[:60], refresh=False)
        self.bar.update(1)
        if self._done >= self.total:
            self.close()

    def close(self) -> None:
        if self in _open:
            _open.remove(self)
            self.bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
