"""The bench's cold compile passes its cache folder to the loader: it compiles there, lazy
groups too, and neither sets nor deletes an environment variable to get there."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from itogen.runtime.bench.scaling import cold_compile
from itogen.runtime.core.compile import cache_dir

PLANAR = Path(__file__).resolve().parents[2] / "generated" / "planar_arm_2"


class _ReadOnlyEnviron(dict):
    """``os.environ`` for the test: it reads as the real one, and any write fails."""

    def _refuse(self, *args, **kwargs):
        raise AssertionError(f"os.environ written: {args!r}")

    __setitem__ = __delitem__ = pop = popitem = clear = update = setdefault = _refuse


def test_a_cold_compile_uses_the_folder_given_and_leaves_os_environ_alone(tmp_path,
                                                                          monkeypatch):
    """Every library of a cold compile, and of a lazy group compiled after it, is in the
    folder given; the default cache gets none; os.environ is never written (the bench used
    to swap ITOGEN_CACHE_DIR for this)."""
    default = cache_dir()
    before = set(default.iterdir()) if default.is_dir() else set()
    environ = dict(os.environ)
    monkeypatch.setattr(os, "environ", _ReadOnlyEnviron(os.environ))
    cache = tmp_path / "cold"
    gen, first_load, lazy = cold_compile(PLANAR, cache)
    assert first_load > 0 and lazy == 0.0
    lazy_function = "force_observer_step"
    assert lazy_function not in gen._functions            # its group is compiled lazily
    getattr(gen, lazy_function)                            # compiles the force group now
    for name in ("control_step_fixed", "psi", lazy_function):
        library = gen.library_for(name)
        assert library is not None and cache in library.parents, (name, library)
    monkeypatch.undo()
    assert dict(os.environ) == environ
    after = set(default.iterdir()) if default.is_dir() else set()
    assert after == before, sorted(p.name for p in after - before)


def test_a_cold_compile_refuses_a_cache_that_is_not_empty(tmp_path):
    """A compile into a folder that holds anything might find it there: not cold."""
    (tmp_path / "cache").mkdir()
    (tmp_path / "cache" / "left.txt").write_text("")
    with pytest.raises(ValueError, match="not empty"):
        cold_compile(PLANAR, tmp_path / "cache")
