"""A force record: ``t, q_1..q_n, tau_1..tau_n`` (the manifest's joint order) or the same columns
named ``q_<joint>``, ``tau_<joint>``, in any order; optional truth columns ``tau_ext_i`` (or
``tau_ext_<joint>``) from a simulation. Every problem is one line."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from itogen.runtime.core.csv_table import (
    DataError,
    check_data_path,
    header_problems,
    numbers,
    read_table,
    uniform_dt,
)
from itogen.runtime.core.records import first_non_finite

FORMAT = ("a CSV with header t,q_1..q_n,tau_1..tau_n (or q_<joint>, tau_<joint>; optional "
          "tau_ext_…) and one row per sample")


@dataclass(frozen=True)
class ForceRecord:
    """Samples along the first axis: t (N), q and τ (N × n), the true τ_ext when the record
    has it."""

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    dt: float
    tau_ext: np.ndarray | None = None


def _columns(header: list[str], joints: list[str], prefix: str) -> list[str] | None:
    """The header's names of one quantity, in joint order: by index or by joint name."""
    for names in ([f"{prefix}_{j + 1}" for j in range(len(joints))],
                  [f"{prefix}_{name}" for name in joints]):
        if all(name in header for name in names):
            return names
    return None


def read_force_record(path: str | Path, joints: list[str]) -> ForceRecord:
    """Read a force record for a robot whose q has the joints ``joints`` (manifest order)."""
    path = check_data_path(path, "pass a .csv force record")
    source = str(path)
    header, rows = read_table(path, FORMAT, example="t,q_1,...")
    n = len(joints)
    q, tau = _columns(header, joints, "q"), _columns(header, joints, "tau")
    if "t" not in header or q is None or tau is None:
        by_index = ["t"] + [f"q_{j + 1}" for j in range(n)] + [f"tau_{j + 1}" for j in range(n)]
        unknown = sorted({h.split("_", 1)[1] for h in header if h.startswith(("q_", "tau_"))
                          and not h.startswith("tau_ext_")} - set(joints)
                         - {str(j + 1) for j in range(n)})
        hint = (f"; {', '.join(unknown)} not among the robot's joints ({', '.join(joints)})"
                if unknown else "")
        raise DataError(f"{source}: header must hold t,q_1..q_{n},tau_1..tau_{n} (or "
                        f"q_<joint>, tau_<joint> for the robot's {n} joints); got "
                        f"{','.join(header)} ({header_problems(header, by_index)}){hint}")
    ext = _columns(header, joints, "tau_ext")
    data = numbers(rows, len(header), source)
    take = {name: data[:, header.index(name)] for name in header}
    found = first_non_finite({"t": data[:, [header.index("t")]].T,
                              "q": np.array([take[c] for c in q]),
                              "tau": np.array([take[c] for c in tau])})
    if found is not None:
        name, j, k = found
        column = "t" if name == "t" else (q if name == "q" else tau)[j]
        raise DataError(f"{source}: non-finite value in {column} at row {k + 2} (sample {k})")
    t = take["t"]
    if t.size < 3:
        raise DataError(f"{source}: {t.size} samples; a record needs at least 3")
    return ForceRecord(t=t, q=np.column_stack([take[c] for c in q]),
                       tau=np.column_stack([take[c] for c in tau]), dt=uniform_dt(t, source),
                       tau_ext=None if ext is None else np.column_stack([take[c] for c in ext]))


def write_force_record(path: str | Path, record: ForceRecord, joints: list[str]) -> Path:
    """The record as the reader takes it (by index; τ_ext when known), 17 digits."""
    n = len(joints)
    names = (["t"] + [f"q_{j + 1}" for j in range(n)] + [f"tau_{j + 1}" for j in range(n)]
             + ([f"tau_ext_{j + 1}" for j in range(n)] if record.tau_ext is not None else []))
    blocks = [record.t[:, None], record.q, record.tau] + (
        [record.tau_ext] if record.tau_ext is not None else [])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, np.hstack(blocks), delimiter=",", header=",".join(names), comments="",
               fmt="%.17g")
    return path
