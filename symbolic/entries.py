"""What a layer hands the code generator: a Function to generate (:class:`Entry`), and for a
``mapaccum`` or ``map`` of a per-sample Function, how the loader rebuilds it from that Function
when it runs the CasADi VM (:class:`Fallback`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import casadi as ca


@dataclass(frozen=True)
class Entry:
    """A generated Function. A ``mapaccum`` or ``map`` of a per-sample Function ``base`` is
    serialized as that Function only (10× smaller); ``fallback`` tells the loader how to
    rebuild it when it runs the CasADi VM (:meth:`manifest_fallback`)."""

    fn: ca.Function
    base: ca.Function | None = None
    fallback: Fallback | None = None
    #: False for solvers (IPOPT): serialized only, no C.
    compiled: bool = True

    def manifest_fallback(self) -> dict | None:
        return None if self.fallback is None else self.fallback.manifest(self)


@dataclass(frozen=True)
class Fallback:
    """How the loader rebuilds an entry from its serialized ``base``.

    ``kind``: "mapaccum", "map" or "none" (compiled only). ``reduce_in``/``reduce_out``: the
    map's inputs shared by every sample and its outputs summed, by port name; ``outputs``:
    the entry's outputs as the base's output names, where the order differs; ``block``: the
    map is a map of ``block``-sample maps; ``accumulated``: how many of a mapaccum's first
    inputs and outputs are carried from sample to sample.
    """

    kind: str
    n: int | None = None
    reduce_in: tuple[str, ...] = ()
    reduce_out: tuple[str, ...] = ()
    outputs: tuple[str, ...] | None = None
    block: int | None = None
    accumulated: int = 1

    def manifest(self, entry: Entry) -> dict:
        """The manifest's ``fallback`` record (port indices, as the loader reads them)."""
        if self.kind == "none":
            return {"kind": "none"}
        base = entry.base
        record = {"kind": self.kind, "base": base.name(), "n": self.n}
        if self.kind == "map":
            record["reduce_in"] = [base.index_in(name) for name in self.reduce_in]
            record["reduce_out"] = [base.index_out(name) for name in self.reduce_out]
        if self.block is not None:
            record["block"] = self.block
        if self.outputs is not None:
            record["outputs"] = [base.index_out(name) for name in self.outputs]
        if self.accumulated != 1:
            record["accumulated"] = self.accumulated
        return record


def mapaccum_entry(base: ca.Function, fn: ca.Function, n: int, *,
                   outputs: tuple[str, ...] | None = None, accumulated: int = 1) -> Entry:
    """``fn``, a ``mapaccum`` of ``base`` over ``n`` samples (``outputs``, ``accumulated`` as
    in Fallback)."""
    return Entry(fn, base, Fallback("mapaccum", n, outputs=outputs, accumulated=accumulated))


def map_entry(base: ca.Function, fn: ca.Function, n: int, reduce_in=(), reduce_out=(),
              block: int | None = None) -> Entry:
    """``fn``, a serial ``map`` of ``base`` over ``n`` samples, by port names."""
    return Entry(fn, base, Fallback("map", n, tuple(reduce_in), tuple(reduce_out), block=block))
