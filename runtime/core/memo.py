"""A memo: what a run computes once, kept by the object its caller owns and hands on.

A run that asks for the same expensive result twice (``itogen reproduce``'s Chapter 5 and 6
sections take the numbers their checks computed; the Chapter 5 terms, gradient check and figure
ask for the same predictions) passes one :class:`Memo` to each step that may ask. Two memos
share nothing, and there is no memo a module keeps for itself: a caller that passes none gets
its results computed afresh.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any, TypeVar

T = TypeVar("T")


class Memo:
    """Results by key, each computed by the first caller that asks for it.

    A key is a tuple whose first entry names the computation (``("run_sensitivity", …)``), so
    that two computations cannot collide; the other entries are every input the result depends
    on, in a hashable form. A result is returned as stored: a caller that changes it copies it
    first. One thread at a time.
    """

    def __init__(self) -> None:
        self._results: dict[Hashable, Any] = {}

    def get(self, key: tuple, compute: Callable[[], T]) -> T:
        """The result under ``key``, computed by ``compute()`` if this memo has none."""
        if key not in self._results:
            self._results[key] = compute()
        return self._results[key]

    def __contains__(self, key: tuple) -> bool:
        return key in self._results

    def __len__(self) -> int:
        return len(self._results)
