"""What every figure module shares: the headless matplotlib backend, joint labels, saving.

The figures themselves are beside their chapters: :mod:`runtime.control.plots` (Chapter 4),
:mod:`runtime.sensitivity.plots` (Chapter 5), :mod:`runtime.estimation.plots` (Chapter 6).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the headless backend)

#: The Phantom's joints (joint 2 is locked, SPEC §1.1).
JOINT_LABELS = ("joint 1", "joint 3")

__all__ = ["JOINT_LABELS", "joint_labels", "plt", "save"]


def joint_labels(n: int) -> tuple[str, ...]:
    return JOINT_LABELS if n == 2 else tuple(f"joint {i + 1}" for i in range(n))


def save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
