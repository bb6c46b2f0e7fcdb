"""Resolve a model name or a user's model file (a Python file defining ``build()``)."""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from pathlib import Path

from symbolic.lagrangian import ModelError, RobotModel
from symbolic.models.phantom_omni import phantom_omni
from symbolic.models.planar_arm import planar_arm

#: Built-in models by name; the first two are generated and committed under generated/.
BUILTIN_MODELS: dict[str, Callable[[], RobotModel]] = {
    "phantom_omni": lambda: phantom_omni("consistent"),
    "planar_arm_2": lambda: planar_arm(2),
    "phantom_omni_printed": lambda: phantom_omni("printed"),
    "planar_arm_3": lambda: planar_arm(3),
}

#: The models whose generated code is committed.
COMMITTED_MODELS = ("phantom_omni", "planar_arm_2")


def builtin_names() -> list[str]:
    """Names accepted by ``--model``."""
    return list(BUILTIN_MODELS)


def load_model(name: str) -> RobotModel:
    """Build a built-in model by name, or raise :class:`ModelError` listing the names."""
    if name not in BUILTIN_MODELS:
        raise ModelError(f"unknown model {name!r}; built-in models: {', '.join(BUILTIN_MODELS)} "
                         "(or pass --model-file PATH)")
    return BUILTIN_MODELS[name]()


def load_model_file(path: str | Path) -> RobotModel:
    """Import a user's model file and call its ``build() -> RobotModel``."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"model file {str(path)!r} does not exist")
    spec = importlib.util.spec_from_file_location(f"itogen_user_model_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        raise ModelError(f"model file {str(path)!r} failed to import: "
                         f"{type(exc).__name__}: {exc}") from exc
    build = getattr(module, "build", None)
    if not callable(build):
        raise ModelError(f"model file {str(path)!r} defines no build() -> RobotModel")
    try:
        model = build()
    except ModelError:
        raise
    except Exception as exc:
        raise ModelError(f"model file {str(path)!r}: build() failed: "
                         f"{type(exc).__name__}: {exc}") from exc
    if not isinstance(model, RobotModel):
        raise ModelError(f"model file {str(path)!r}: build() returned "
                         f"{type(model).__name__}, not a RobotModel")
    return model
