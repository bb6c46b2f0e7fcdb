"""A numeric CSV table as records are written (header, one row per sample), read so that every
problem is one line naming the file, the row or the column: shared by the master–slave records
and the force records."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from itogen.runtime.core.errors import ItogenError


class DataError(ItogenError):
    """A data file that cannot be used: one line naming the file and what is wrong."""


def check_data_path(path: str | Path, what: str) -> Path:
    """The path of a data file that exists and is a regular file; ``what`` says what to pass."""
    path = Path(path)
    if not path.exists():
        raise DataError(f"data file {str(path)!r} does not exist ({what})")
    if path.is_dir():
        raise DataError(f"data file {str(path)!r} is a folder; {what}")
    if not path.is_file():
        raise DataError(f"data file {str(path)!r} is not a regular file (a device or pipe); "
                        f"{what}")
    return path


def read_table(path: Path, expected: str, *, example: str) -> tuple[list[str], list[list[str]]]:
    """The stripped header and the data rows (trailing blank lines dropped) of a CSV;
    ``expected`` describes the file for the messages, ``example`` its first columns."""
    source = str(path)
    with open(path, "rb") as f:
        if b"\x00" in f.read(1 << 16):
            raise DataError(f"{source}: not a text file (it holds NUL bytes); expected "
                            f"{expected}")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:   # a BOM (Excel) is fine
            reader = csv.reader(f)
            try:
                header = [h.strip() for h in next(reader)]
            except StopIteration:
                raise DataError(f"{source}: empty file; expected {expected}") from None
            rows = list(reader)
    except UnicodeDecodeError as exc:
        raise DataError(f"{source}: not a text file (byte {exc.object[exc.start]:#04x} at "
                        f"offset {exc.start} is not UTF-8); expected {expected}") from None
    except csv.Error as exc:   # e.g. a field over csv.field_size_limit()
        raise DataError(f"{source}: not a CSV ({exc}); expected {expected}") from None
    while rows and not any(field.strip() for field in rows[-1]):   # trailing blank lines
        rows.pop()
    if not any(header):
        raise DataError(f"{source}: line 1 is blank; expected {expected}")
    if len(header) == 1 and (sep := next((c for c in ";\t| " if c in header[0]), None)):
        raise DataError(f"{source}: fields are separated by {sep!r}; a record's fields are "
                        f"separated by commas ({example})")
    return header, rows


def numbers(rows: list[list[str]], width: int, source: str) -> np.ndarray:
    """The rows as floats (rows × width); a ragged row or a non-number is named by its line."""
    if not rows:
        raise DataError(f"{source}: a header and no data rows; a record needs at least 3 "
                        "samples, one row each")
    data = np.empty((len(rows), width))
    for k, row in enumerate(rows):
        if len(row) != width:
            raise DataError(f"{source}: row {k + 2} has {len(row)} fields, expected {width}")
        try:
            data[k] = [float(v) for v in row]
        except ValueError:
            bad = next(v for v in row if not _is_number(v))
            raise DataError(f"{source}: non-numeric value {bad!r} at row {k + 2}") from None
    return data


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def increasing_steps(t: np.ndarray, source: str, where) -> tuple[np.ndarray, float]:
    """The steps of a time column and their median; time that does not increase is refused,
    ``where(k)`` naming the sample k + 1 that does not (e.g. "row 5", "message 4")."""
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        raise DataError(f"{source}: time does not increase at {where(k)} (t = {t[k]!r} then "
                        f"{t[k + 1]!r})")
    return steps, float(np.median(steps))


def uniform_dt(t: np.ndarray, source: str) -> float:
    """The sample spacing of a time column that increases uniformly (to 1e-6 of a step)."""
    # Rows are numbered as in the file: the header is row 1, sample k is row k + 2.
    steps, dt = increasing_steps(t, source, lambda k: f"row {k + 3}")
    off = np.abs(steps - dt)
    bad = np.flatnonzero(off > 1e-6 * dt)
    if bad.size:
        k = int(bad[0])
        raise DataError(f"{source}: sampling is not uniform: step {steps[k]!r} into row {k + 3} "
                        f"differs from dt = {dt!r}; {bad.size} of {steps.size} steps jitter, "
                        f"by up to {off.max():.3g} s ({off.max() / dt:.1%} of a step, RMS "
                        f"{np.sqrt(np.mean(off ** 2)) / dt:.1%}) (resample the record onto a "
                        "uniform grid first)")
    return dt


def header_problems(header: list[str], expected: list[str]) -> str:
    """What is wrong with a header that should hold ``expected`` in any order."""
    twice = sorted({h for h in header if header.count(h) > 1})
    missing = [h for h in expected if h not in header]
    extra = [h for h in header if h not in expected]
    return "; ".join(part for part in (
        f"twice: {', '.join(twice)}" if twice else "",
        f"missing or misnamed: {', '.join(missing)}" if missing else "",
        f"not a record's column: {', '.join(extra)}" if extra else "") if part)
