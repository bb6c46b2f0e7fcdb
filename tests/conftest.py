"""Shared fixtures: built models, the generated/ folder, and an isolated compile cache."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # the suite runs from any directory, installed or not
    sys.path.insert(0, str(ROOT))

from itogen.symbolic.codegen import groups  # noqa: E402
from itogen.symbolic.codegen.committed import COMMITTED_MODELS, load_workspace  # noqa: E402
from itogen.symbolic.codegen.workspace import Workspace  # noqa: E402
from itogen.symbolic.dynamics.models import phantom_omni, planar_arm  # noqa: E402

# Deterministic, no example database written into the project (CI and local runs agree).
settings.register_profile("itogen", deadline=None, derandomize=True, database=None,
                          print_blob=True)
settings.load_profile("itogen")

#: Builders of the models the suite checks, by the key tests parametrize over.
MODEL_BUILDERS = {
    "phantom_omni": lambda: phantom_omni(),
    "phantom_omni_printed": lambda: phantom_omni("printed"),
    "planar_arm_2": lambda: planar_arm(2),
    "planar_arm_3": lambda: planar_arm(3),
    "planar_arm_2_friction": lambda: planar_arm(2, friction=[0.1, 0.2]),
}


@pytest.fixture(scope="session", autouse=True)
def isolated_cache(tmp_path_factory) -> Path:
    """Point ``ITOGEN_CACHE_DIR`` at a session temp folder: tests never touch the user's cache.
    Under pytest-xdist the workers share it (the folder above each worker's own temp folder
    is the session's), so a URDF's model is generated and compiled once a run, not once a
    worker: the cache's file locks make that safe across processes. A test that looks at what
    a command added to the cache gives the command a cache of its own."""
    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    cache = shared / "itogen-cache"
    cache.mkdir(exist_ok=True)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ITOGEN_CACHE_DIR", str(cache))
        mp.delenv("ITOGEN_REQUIRE_COMPILED", raising=False)
        yield cache


@pytest.fixture(scope="session")
def models() -> dict:
    """Every model of :data:`MODEL_BUILDERS`, built once per session."""
    return {key: build() for key, build in MODEL_BUILDERS.items()}


@pytest.fixture(scope="session")
def workspaces(models) -> dict:
    """A workspace of each model of :data:`MODEL_BUILDERS` (its Functions built once)."""
    return {key: Workspace(model) for key, model in models.items()}


@pytest.fixture(scope="session")
def generated_root() -> Path:
    """The committed ``generated/`` folder of the source tree."""
    return ROOT / "generated"


@pytest.fixture(scope="session")
def committed_workspaces() -> dict:
    """The workspaces (model and generate options) whose generated code is committed."""
    return {name: load_workspace(name) for name in COMMITTED_MODELS}


@pytest.fixture(scope="session")
def committed_models(committed_workspaces) -> dict:
    """The models whose generated code is committed, by name."""
    return {name: ws.model for name, ws in committed_workspaces.items()}


@pytest.fixture(scope="session")
def committed_functions(committed_workspaces) -> dict:
    """For each committed model, every generated Function in memory, by name (the references
    of the C and ``.casadi`` files; built once, ~1 s a model)."""
    return {name: groups.all_functions(ws) for name, ws in committed_workspaces.items()}
