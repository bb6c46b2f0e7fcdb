"""How a long symbolic job reports its stages without importing the runtime that draws them
(``runtime.core.progress.Progress`` is one such reporter)."""

from __future__ import annotations

from typing import Protocol


class Steps(Protocol):
    """``remaining(k)``: k more steps follow the ones done; ``running``: the one that runs
    now; ``step``: it is done."""

    def remaining(self, count: int) -> None: ...
    def running(self, message: str) -> None: ...
    def step(self, message: str = "") -> None: ...


class Silent:
    """A :class:`Steps` that reports nothing."""

    def remaining(self, count: int) -> None:
        pass

    def running(self, message: str) -> None:
        pass

    def step(self, message: str = "") -> None:
        pass
