"""Writing a command's output files all or nothing."""

from __future__ import annotations

import os
from pathlib import Path


def write_all(out, writers: dict) -> list[Path]:
    """Each ``name → write(path)`` written to a temporary file in ``out``, then all renamed:
    on any failure nothing is left (nor ``out``, if it was made for them)."""
    out = Path(out)
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    temps = {name: out / f".{Path(name).stem}.{os.getpid()}.tmp{Path(name).suffix}"
             for name in writers}
    try:
        for name, write in writers.items():
            write(temps[name])
        for name, tmp in temps.items():
            os.replace(tmp, out / name)
    except BaseException:
        for tmp in temps.values():
            tmp.unlink(missing_ok=True)
        if made and not any(out.iterdir()):
            out.rmdir()
        raise
    return [out / name for name in writers]
