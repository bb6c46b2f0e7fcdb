"""itogen.load: compiled C, serialized and in-memory Functions agree; bad folders are refused.

Equivalence as CasADi's own tests check it: the compiled library (``casadi.external``), the
serialized ``Function.load`` and the in-memory symbolic Function give the same outputs at
random inputs to 1e-12.
"""

from __future__ import annotations

import json
import os
import shutil
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import itogen
from itogen.runtime.core import loader
from itogen.runtime.core.compile import compiler
from itogen.runtime.core.errors import ItogenError
from itogen.symbolic.codegen.committed import COMMITTED_MODELS
from tests.core.draw_inputs import assert_same_outputs, draws, outputs, serialized, signature

ROOT = Path(__file__).resolve().parents[2]
GENERATED = ROOT / "generated"
HAVE_CC = compiler() is not None

@pytest.fixture(scope="session")
def loaded() -> dict:
    """``runtime.load(name)`` of every committed model, compiled once into the session cache."""
    if not HAVE_CC:
        return {}
    with warnings.catch_warnings(), ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        warnings.simplefilter("error", loader.FallbackWarning)  # a fallback here is a failure
        return dict(zip(COMMITTED_MODELS, pool.map(itogen.load, COMMITTED_MODELS), strict=True))


# -- equivalence -------------------------------------------------------------------------------


def manifest_functions(name, *, compiled):
    manifest = json.loads((GENERATED / name / "manifest.json").read_text())
    return [(name, fn_name) for fn_name, info in sorted(manifest["functions"].items())
            if compiled is None or info.get("compiled", True) == compiled]


def _sensitivity(name, fn_name):
    info = json.loads((GENERATED / name / "manifest.json").read_text())["functions"][fn_name]
    return info["group"].startswith("sensitivity")


# The Chapter 5 functions run 10⁴-sample horizons and need plausible inputs (a random θ makes
# M(q) singular and the 64 × 64 solve fail): test_sensitivity_functions_agree covers them.
COMPILED = [pair for name in COMMITTED_MODELS for pair in manifest_functions(name, compiled=True)
            if not _sensitivity(*pair)]
SENSITIVITY = [pair for name in COMMITTED_MODELS
               for pair in manifest_functions(name, compiled=True) if _sensitivity(*pair)]
NOT_COMPILED = [pair for name in COMMITTED_MODELS
                for pair in manifest_functions(name, compiled=False)]
EVERY_FUNCTION = [pair for name in COMMITTED_MODELS
                  for pair in manifest_functions(name, compiled=None)]


def ids(pairs):
    return [f"{a}-{b}" for a, b in pairs]


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
@pytest.mark.parametrize(("name", "fn_name"), COMPILED, ids=ids(COMPILED))
def test_compiled_serialized_and_symbolic_agree(loaded, committed_functions, name, fn_name):
    generated = loaded[name]
    assert generated.compiled
    compiled = getattr(generated, fn_name)
    # its name is its C symbol: the model's prefix and the function's name
    assert compiled.is_a("External") and compiled.name() == f"itogen_{name}_{fn_name}"
    symbolic_fn = committed_functions[name][fn_name]
    saved = serialized(generated.folder, generated.manifest, fn_name)
    assert signature(compiled) == signature(symbolic_fn)
    for seed, args in enumerate(draws(generated.manifest, fn_name, seed=sum(fn_name.encode()))):
        reference = outputs(symbolic_fn, args)
        assert_same_outputs(fn_name, reference, outputs(compiled, args), f"compiled, draw {seed}")
        assert_same_outputs(fn_name, reference, outputs(saved, args), f"serialized, draw {seed}")


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
@pytest.mark.parametrize(("name", "fn_name"), NOT_COMPILED, ids=ids(NOT_COMPILED))
def test_functions_marked_not_compiled_load_serialized(loaded, name, fn_name):
    fn = getattr(loaded[name], fn_name)
    assert not fn.is_a("External") and fn.name() == fn_name


@pytest.mark.parametrize(("name", "fn_name"), EVERY_FUNCTION, ids=ids(EVERY_FUNCTION))
def test_fallback_functions_have_the_manifest_signature(name, fn_name):
    """A fallback Function is a drop-in: same name, port names and shapes as the compiled one;
    one the manifest marks compiled-only is refused with a LoadError that says why."""
    folder = GENERATED / name
    manifest = json.loads((folder / "manifest.json").read_text())
    expected = {kind: manifest["functions"][fn_name][kind] for kind in ("inputs", "outputs")}
    if manifest["functions"][fn_name].get("fallback", {}).get("kind") == "none":
        with pytest.raises(loader.LoadError, match="only available compiled"):
            loader.load_serialized(folder, fn_name, manifest)
        return
    fallback = loader.load_serialized(folder, fn_name, manifest)
    assert fallback.name() == fn_name
    assert signature(fallback) == expected


def test_in_memory_model_functions_are_the_generated_ones(committed_workspaces,
                                                         committed_functions):
    """The dynamics Functions compared above are the workspace's own model Functions."""
    for name, ws in committed_workspaces.items():
        for fn_name in ("M", "N", "energy", "C", "psi", "psi_jac", "G"):
            assert committed_functions[name][fn_name] is ws.function(fn_name)


# -- refusals ----------------------------------------------------------------------------------


@pytest.fixture
def folder_copy(tmp_path) -> Path:
    """A copy of generated/phantom_omni to damage."""
    return Path(shutil.copytree(GENERATED / "phantom_omni", tmp_path / "phantom_omni"))


def assert_one_line_load_error(target, match):
    with pytest.raises(loader.LoadError, match=match) as info:
        itogen.load(target)
    message = str(info.value)
    assert "\n" not in message, f"not one line: {message!r}"
    assert isinstance(info.value, ItogenError)
    return message


@pytest.mark.parametrize("file", ["dynamics.c", "functions.casadi.bz2", "observer.h"])
def test_corrupted_file_is_refused(folder_copy, file):
    path = folder_copy / file
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0x20
    path.write_bytes(bytes(data))
    message = assert_one_line_load_error(folder_copy, "sha256")
    assert file in message and "itogen generate" in message


def test_missing_listed_file_is_refused(folder_copy):
    (folder_copy / "functions.casadi.bz2").unlink()
    assert_one_line_load_error(folder_copy, "functions.casadi.bz2 is missing")


def test_other_casadi_version_is_refused(folder_copy):
    path = folder_copy / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["casadi_version"] = "3.6.0"
    path.write_text(json.dumps(manifest))
    message = assert_one_line_load_error(folder_copy, "casadi 3.6.0")
    assert ca.__version__ in message


@pytest.mark.parametrize("content", [None, "{not json", "{}"])
def test_missing_or_unreadable_manifest_is_refused(folder_copy, content):
    path = folder_copy / "manifest.json"
    if content is None:
        path.unlink()
    else:
        path.write_text(content)
    assert_one_line_load_error(folder_copy, "manifest")


def test_unknown_name_is_refused():
    message = assert_one_line_load_error("no_such_model", "no generated model 'no_such_model'")
    for name in COMMITTED_MODELS:
        assert name in message  # lists the known models


# -- fallback and the compile cache ------------------------------------------------------------


@pytest.fixture
def no_compiler(monkeypatch, tmp_path) -> Path:
    """CC points nowhere, and a fresh empty cache."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setenv("ITOGEN_CACHE_DIR", str(cache))
    monkeypatch.delenv("ITOGEN_REQUIRE_COMPILED", raising=False)
    return cache


def test_without_compiler_falls_back_with_one_warning(no_compiler, committed_functions):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        generated = itogen.load("phantom_omni")
    fallback = [w for w in caught if issubclass(w.category, loader.FallbackWarning)]
    assert len(fallback) == 1, [str(w.message) for w in caught]
    assert "/nonexistent/cc" in str(fallback[0].message)
    assert not generated.compiled and generated.library is None
    assert not no_compiler.exists() or not any(no_compiler.rglob("*.so"))
    assert sorted(generated.function_names) == sorted(generated.manifest["functions"])
    for fn_name in ("M", "N", "psi_jac", "control_step_thesis"):
        if fn_name not in generated.manifest["functions"]:
            continue
        for args in draws(generated.manifest, fn_name, seed=5):
            reference = outputs(committed_functions["phantom_omni"][fn_name], args)
            got = outputs(getattr(generated, fn_name), args)
            assert_same_outputs(fn_name, reference, got, "fallback")


@pytest.mark.parametrize("how", ["env", "keyword"])
def test_require_compiled_turns_fallback_into_error(no_compiler, monkeypatch, how):
    kwargs = {}
    if how == "env":
        monkeypatch.setenv("ITOGEN_REQUIRE_COMPILED", "1")
    else:
        kwargs["require_compiled"] = True
    with warnings.catch_warnings():
        warnings.simplefilter("error", loader.FallbackWarning)
        with pytest.raises(loader.LoadError, match="no C compiler") as info:
            itogen.load("phantom_omni", **kwargs)
    assert "\n" not in str(info.value)


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_library_is_cached_outside_the_tree_and_reused(loaded, isolated_cache):
    first = loaded["phantom_omni"]
    library = first.library
    assert library is not None and library.is_file()
    assert library.resolve().is_relative_to(isolated_cache.resolve())
    assert not library.resolve().is_relative_to(ROOT)
    assert not list(GENERATED.rglob("*.so")) and not list(GENERATED.rglob("*.o"))
    stat = library.stat()
    second = itogen.load("phantom_omni")
    assert second.library == library
    assert library.stat().st_mtime_ns == stat.st_mtime_ns and library.stat().st_ino == stat.st_ino
    assert len(list(library.parent.iterdir())) == 1, "a temp file was left in the cache"


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_sensitivity_functions_agree(loaded):
    """Compiled Chapter 5 functions equal their serialized forms at plausible inputs (Test A
    reference, nominal θ, the observer's steady covariance)."""
    from itogen.runtime.core.scenario import load_scenario
    from itogen.runtime.sensitivity import analysis as sensitivity
    from itogen.runtime.sensitivity import worst_case

    names = {fn for _, fn in SENSITIVITY}
    if not names:
        pytest.skip("no model generates the sensitivity group")
    generated = loaded["phantom_omni"]
    sc = load_scenario("test-a")
    ctrl = sc.ctrl_vector(generated.manifest["layouts"]["ctrl"], generated.n)
    state0, x_d, qddot_d, weights, _ = sensitivity.horizon_inputs(generated, sc, "fixed")
    th = generated.theta_nominal + 0.5 * generated.theta_halfwidth
    horizon = [state0, x_d, qddot_d, ctrl, th, generated.theta_nominal]
    x_rest = np.zeros(4)
    P, z = worst_case._steady_observer(generated, sc, "fixed", ctrl, x_rest)
    steady = [np.concatenate([th, z]), np.concatenate([P, x_rest, ctrl, generated.theta_nominal])]
    cases = {"mse_horizon_fixed": horizon, "mse_horizon_lyapunov": horizon,
             "steady_state_fixed": steady,
             "mse_step_fixed": [state0, x_d[:, 0], qddot_d[:, 0], ctrl, th,
                                generated.theta_nominal],
             "error_dynamics_printed": [x_d[:, 0], np.zeros(2), np.eye(4), np.ones((4, 2)),
                                        1e-3 * np.eye(2), 1e-2, 1e-5,
                                        generated.theta_nominal]}
    for fn_name, args in cases.items():
        if fn_name not in names:
            continue
        compiled = getattr(generated, fn_name)
        saved = serialized(generated.folder, generated.manifest, fn_name)
        assert compiled.is_a("External")
        assert_same_outputs(fn_name, outputs(saved, args), outputs(compiled, args), "compiled")
    # The adjoint sweep has no serialized form; test_sensitivity checks it against central
    # differences of the horizon.


def test_reads_the_format_the_generator_writes():
    """The runtime keeps its own copy of the manifest format (it imports nothing from
    symbolic/); the copy and the generator's value, and the committed manifests, agree."""
    from itogen.symbolic.codegen import writer

    assert loader.MANIFEST_FORMAT == writer.MANIFEST_FORMAT
    for name in COMMITTED_MODELS:
        manifest = loader.resolve_folder(name) / loader.MANIFEST
        assert json.loads(manifest.read_text())["format"] == writer.MANIFEST_FORMAT


@pytest.mark.skipif(not HAVE_CC, reason="no C compiler")
def test_groups_compiles_only_what_is_named(tmp_path, monkeypatch):
    """``load(…, groups=…)`` compiles those groups (a library each) and nothing else; a
    function of another group compiles its group on first call, into a library of its own
    that a default load then reuses; an unknown group is refused naming the real ones."""
    monkeypatch.setenv("ITOGEN_CACHE_DIR", str(tmp_path))
    gen = itogen.load("planar_arm_2", groups=("dynamics",))
    libraries = sorted(p.name for p in tmp_path.glob("planar_arm_2-*/*.so"))
    assert libraries == ["libplanar_arm_2_dynamics.so"]
    assert gen.compiled and gen.library_for("psi").name == "libplanar_arm_2_dynamics.so"
    assert gen.library_for("control_step_fixed").name == "libplanar_arm_2_control_fixed.so"
    assert len(list(tmp_path.glob("planar_arm_2-*/*.so"))) == 2
    full = itogen.load("planar_arm_2")
    eager = set(full.manifest["groups"]) - set(full.manifest["lazy_groups"])
    compiled = {v["group"] for v in full.manifest["functions"].values() if v.get("compiled", 1)}
    assert len(list(tmp_path.glob("planar_arm_2-*/*.so"))) == len(eager & compiled)
    with pytest.raises(itogen.LoadError, match="no function group 'dynamic' .*dynamics"):
        itogen.load("planar_arm_2", groups=("dynamic",))
