"""The built-in models by name, and a user's model file (a Python file defining ``build()``)."""

from __future__ import annotations

import importlib.util
import traceback
from collections.abc import Callable
from pathlib import Path

from itogen.symbolic.dynamics.lagrangian import ModelError, RobotModel
from itogen.symbolic.dynamics.models.phantom_omni import phantom_omni
from itogen.symbolic.dynamics.models.planar_arm import planar_arm

#: Built-in models by name (:data:`symbolic.codegen.committed.COMMITTED_MODELS` are generated
#: and committed under generated/).
BUILTIN_MODELS: dict[str, Callable[[], RobotModel]] = {
    "phantom_omni": lambda: phantom_omni("consistent"),
    "planar_arm_2": lambda: planar_arm(2),
    "phantom_omni_printed": lambda: phantom_omni("printed"),
    "planar_arm_3": lambda: planar_arm(3),
}


def builtin_names() -> list[str]:
    """Names accepted by ``--model``."""
    return list(BUILTIN_MODELS)


def load_model(name: str) -> RobotModel:
    """Build a built-in model by name, or raise :class:`ModelError` listing the names."""
    if name not in BUILTIN_MODELS:
        raise ModelError.naming(f"unknown model {name!r}; built-in models: "
                                f"{', '.join(BUILTIN_MODELS)} (or pass {{model_file}} PATH)")
    return BUILTIN_MODELS[name]()


def load_model_file(path: str | Path) -> RobotModel:
    """Import a user's model file and call its ``build() -> RobotModel``.

    Whatever is wrong — no such file, a folder, not a ``.py`` file, invalid Python, an import
    that fails, no ``build()``, a ``build()`` that fails or returns something else — raises a
    :class:`ModelError` whose one line names the file, the problem and what to pass instead.
    """
    path = Path(path)
    name = str(path)
    usage = "{model_file} takes a .py file defining build() -> RobotModel"
    named = name.replace("{", "{{").replace("}", "}}")
    if not path.exists():
        raise ModelError.naming(f"model file {named!r} does not exist ({usage})")
    if path.is_dir():
        raise ModelError.naming(f"model file {named!r} is a folder; {usage}")
    if not path.is_file():
        raise ModelError.naming(f"model file {named!r} is not a regular file (a device or "
                                f"pipe); {usage}")
    if path.suffix != ".py":
        hint = " (for a URDF use {urdf})" if path.suffix.lower() in (".urdf", ".xml") else ""
        raise ModelError.naming(f"model file {named!r} is not a Python file (.py); {usage}{hint}")
    spec = importlib.util.spec_from_file_location(f"itogen_user_model_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except SyntaxError as exc:   # also null bytes and bad encodings
        where = f" at line {exc.lineno}" if exc.lineno else ""
        raise ModelError(f"model file {name!r} is not valid Python: {exc.msg}{where} "
                         f"(`python {name}` shows where)") from exc
    except (Exception, SystemExit) as exc:
        raise ModelError(f"model file {name!r} failed to import{_line_in(exc, path)}: "
                         f"{type(exc).__name__}: {exc}") from exc
    build = getattr(module, "build", None)
    if not callable(build):
        raise ModelError(f"model file {name!r} defines no build() -> RobotModel (add a function "
                         "build() that returns a symbolic.dynamics.lagrangian.RobotModel)")
    try:
        model = build()
    except ModelError:
        raise
    except Exception as exc:
        raise ModelError(f"model file {name!r}: build() failed{_line_in(exc, path)}: "
                         f"{type(exc).__name__}: {exc}") from exc
    if not isinstance(model, RobotModel):
        raise ModelError(f"model file {name!r}: build() returned "
                         f"{type(model).__name__}, not a RobotModel")
    return model


def _line_in(exc: BaseException, path: Path) -> str:
    """`` at line K``: the last line of ``path`` in the exception's traceback, if any."""
    lines = [tb.lineno for tb in traceback.extract_tb(exc.__traceback__)
             if Path(tb.filename).resolve() == path.resolve()]
    return f" at line {lines[-1]}" if lines else ""
