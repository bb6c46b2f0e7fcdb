"""Helpers shared by the tests: the robots' URDFs, scaled closeness, hypothesis strategies,
stderr's lines."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import weakref
from pathlib import Path

import numpy as np
from hypothesis import strategies as st

#: The URDF files that are for the tests alone (tests/fixtures/urdf/README.md lists them).
FIXTURES = Path(__file__).resolve().parent / "fixtures" / "urdf"


def robot_urdf(name: str) -> Path:
    """The URDF of the robot ``name`` (a file's stem): the installed package's own file where
    itogen ships it (``itogen.runtime.robots``), else the test fixture."""
    from itogen.runtime.robots import robot_names, robot_path

    return robot_path(name) if name in robot_names() else FIXTURES / f"{name}.urdf"


def pinocchio_q(pm, q) -> np.ndarray:
    """Pinocchio's configuration of joint angles ``q`` for its model ``pm``: a continuous joint
    is (cos q, sin q)."""
    out = np.empty(pm.nq)
    for joint in pm.joints[1:]:
        angle = q[joint.idx_v]
        out[joint.idx_q:joint.idx_q + joint.nq] = (
            (np.cos(angle), np.sin(angle)) if joint.nq == 2 else angle)
    return out


def tree_states(tree, count: int, seed: int):
    """``count`` random states (q, q̇, q̈) of a kinematic tree, each K × n: q within its joints'
    limits clipped to ±π, q̇ in ±2 and q̈ in ±5 per joint."""
    rng = np.random.default_rng(seed)
    lo = np.array([-np.pi if j.lower is None else max(j.lower, -np.pi) for j in tree.q_joints])
    hi = np.array([np.pi if j.upper is None else min(j.upper, np.pi) for j in tree.q_joints])
    return (rng.uniform(lo, hi, (count, tree.n)), rng.uniform(-2, 2, (count, tree.n)),
            rng.uniform(-5, 5, (count, tree.n)))


def pi_of_theta(theta) -> np.ndarray:
    """A body's ten standard parameters of its log-Cholesky coordinates ``theta`` (numeric)."""
    import casadi as ca

    from itogen.symbolic.identification.consistency import parameters_of_log_cholesky

    return np.array(ca.evalf(parameters_of_log_cholesky(ca.DM(np.asarray(theta, float))))).ravel()


def run_itogen(*args, cwd, timeout=600, env=None) -> subprocess.CompletedProcess:
    """Run ``python -m itogen ARGS`` (the console script's module) in ``cwd``; ``env``: the
    variables to set beside the inherited ones."""
    return subprocess.run([sys.executable, "-m", "itogen", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=timeout,
                          env=None if env is None else {**os.environ, **env})


def assert_close(actual, expected, rtol: float, scale: float, what: str = "") -> None:
    """Assert ``max|actual − expected| ≤ rtol · scale``.

    ``scale`` is the size of the terms that make up ``expected`` (not ``|expected|`` itself),
    so that a value which cancels to ~0 is still compared at the precision of its terms.
    """
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape} ≠ {expected.shape}"
    err = float(np.max(np.abs(actual - expected), initial=0.0))
    assert err <= rtol * scale, (
        f"{what}: max error {err:.3e} > {rtol:.0e} × scale {scale:.3e}\n"
        f"actual   = {actual.tolist()}\nexpected = {expected.tolist()}"
    )


def vectors(lower, upper) -> st.SearchStrategy:
    """Arrays drawn component-wise in ``[lower_i, upper_i]``."""
    parts = [st.floats(float(lo), float(hi), allow_nan=False) for lo, hi in zip(lower, upper,
                                                                                strict=True)]
    return st.tuples(*parts).map(np.array)


def joint_vectors(model) -> st.SearchStrategy:
    """Joint configurations q in the model's valid range."""
    return vectors(model.q_lower, model.q_upper)


def rates(n: int, bound: float) -> st.SearchStrategy:
    """Joint rates with ``|qdot_i| ≤ bound`` [rad/s]."""
    return vectors(-bound * np.ones(n), bound * np.ones(n))


_WORKSPACES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def workspace(model):
    """The tests' workspace of a model, made once per model object (its Functions built once)."""
    from itogen.symbolic.codegen.workspace import Workspace

    if model not in _WORKSPACES:
        _WORKSPACES[model] = Workspace(model)
    return _WORKSPACES[model]


#: One redraw of a progress bar (tqdm): ``label:  42%|███   | 3/7 [00:01<00:02], chunk 3``,
#: or one line of it in a log: ``label:  42% 3/7 [00:01<00:02], chunk 3``.
PROGRESS_BAR = re.compile(r"[^\r\n]*?\d+%(?:\|[^|\r\n]*\|)? \d+/\d+ \[[^\]\r\n]*\]"
                          r"(, [^\r\n]*?)?(?=itogen: |[\r\n]|$)")


def stderr_lines(stderr: str) -> list[str]:
    """The lines of a command's stderr without its progress bars: a bar drawn and closed
    before its delay leaves no newline, so the next message would continue its line."""
    text = PROGRESS_BAR.sub("", stderr.replace("\x1b[A", ""))
    return [line for line in re.split(r"[\r\n]", text) if line.strip()]


class Recorder:
    """A ``symbolic.progress.Steps`` that records what a job reports: the totals it planned,
    the stages it named, the steps it finished."""

    def __init__(self):
        self.plans, self.names, self.done = [], [], 0

    def remaining(self, count):
        self.plans.append(self.done + count)

    def running(self, message):
        self.names.append(message)

    def step(self, message=""):
        self.done += 1
