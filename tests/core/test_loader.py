"""runtime.load: compiled C, serialized and in-memory Functions agree; bad folders are refused.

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

ROOT = Path(__file__).resolve().parents[2]
GENERATED = ROOT / "generated"
HAVE_CC = compiler() is not None
RTOL = 1e-12
N_DRAWS = 5

#: Scalar inputs and packed ``ctrl`` entries by name, as runtime/core/scenarios/test-a.toml sets
#: them; E is "matched" there, n(ω0⁴ + 4ζ0²ω0²), computed per model in :meth:`Draw.value`.
SCALARS = {"dt": 1e-3, "sigma_w": 1e-3, "r_var": 1e-7, "omega0": 20.0, "zeta0": 0.7,
           "tau_max": 0.45, "eps_gain": 1e-18, "omega_c": 2 * np.pi * 50, "zeta_c": 0.9,
           "lp_omega_c": 2 * np.pi * 50, "lp_zeta_c": 0.9, "sigma_e": 1e-3}


@pytest.fixture(scope="session")
def loaded() -> dict:
    """``runtime.load(name)`` of every committed model, compiled once into the session cache."""
    if not HAVE_CC:
        return {}
    with warnings.catch_warnings(), ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        warnings.simplefilter("error", loader.FallbackWarning)  # a fallback here is a failure
        return dict(zip(COMMITTED_MODELS, pool.map(itogen.load, COMMITTED_MODELS), strict=True))


# -- random inputs -----------------------------------------------------------------------------
#
# Inputs are drawn as a scenario would give them (a smooth reference, a covariance like
# test-a.toml's P(0), noise of the stated size), so that every output is finite and the
# comparison exercises the normal paths of the observers and gain laws.


def covariance(rng, n):
    """A random SPD 2n × 2n covariance near test-a.toml's P(0) = diag(1e-6 I, 1e-4 I)."""
    d = np.sqrt(np.array([1e-6] * n + [1e-4] * n))
    A = rng.uniform(-0.1, 0.1, size=(2 * n, 2 * n))
    return d[:, None] * (np.eye(2 * n) + (A + A.T) / 2) * d[None, :]


class Draw:
    """One consistent random operating point of a model: reference, state, covariance."""

    def __init__(self, rng, manifest):
        self.rng, self.manifest, self.n = rng, manifest, manifest["n"]
        lo, hi = np.array(manifest["q_lower"]), np.array(manifest["q_upper"])
        # Near the middle of the range, like test-a.toml's reference (offset 0, amplitude 0.3).
        self.q_c = (lo + hi) / 2 + 0.1 * (hi - lo) * rng.uniform(-1, 1, self.n)
        self.amplitude = rng.uniform(0.05, 0.3, self.n)
        self.P = covariance(rng, self.n)
        w, z = SCALARS["omega0"], SCALARS["zeta0"]
        self.scalars = {**SCALARS, "E": self.n * (w**4 + 4 * z**2 * w**2)}

    def reference(self, columns, shift=0):
        """x_d (2n × columns) and qddot_d: q_c + a sin(2π·0.5 t), t = (k + shift) dt."""
        w = np.pi
        t = SCALARS["dt"] * (np.arange(columns)[None, :] + shift)
        a = self.amplitude[:, None]
        return (np.vstack([self.q_c[:, None] + a * np.sin(w * t), a * w * np.cos(w * t)]),
                -a * w**2 * np.sin(w * t))

    def state(self, columns=1):
        """A state near the reference start, (2n, columns)."""
        x_d = self.reference(1)[0]
        return x_d + self.rng.normal(scale=[[1e-3]] * self.n + [[1e-2]] * self.n,
                                     size=(2 * self.n, columns))

    def gain(self):
        """[Kp Kd] of the fixed law at the SCALARS ω0, ζ0."""
        w, z = SCALARS["omega0"], SCALARS["zeta0"]
        return np.hstack([w**2 * np.eye(self.n), 2 * z * w * np.eye(self.n)])

    def packed(self, layout):
        """A packed vector (``ctrl``, closed-loop state ``s0``) from its manifest layout."""
        n, parts = self.n, []
        x = self.state().ravel()
        for name, size in layout:
            if name in self.scalars:
                value = np.full(size, self.scalars[name])
            elif name in ("x", "x_hat"):
                value = x
            elif name == "P":
                value = self.P.ravel(order="F")
            elif name == "Q_t":
                value = np.eye(2 * n).ravel(order="F")
            elif name in ("wb_kp", "wb_kd"):  # test-a.toml: kp = [1.79, 0.6], kd = [0.03, 0.001]
                value = (1.0 if name == "wb_kp" else 0.01) * self.rng.uniform(0.5, 2.0, size)
            elif name == "K_prev":
                value = self.gain().ravel(order="F")
            else:
                value = np.zeros(size)
            parts.append(np.asarray(value, float).reshape(size))
        return np.concatenate(parts)

    def value(self, name, shape):
        """A value of one input, plausible for its name; unknown names get small normals."""
        rows, columns = shape
        n, manifest, rng = self.n, self.manifest, self.rng
        layouts = manifest.get("layouts", {})
        if name == "theta" and rows == len(manifest["theta_nominal"]):
            nominal = np.array(manifest["theta_nominal"])
            width = np.array(manifest["theta_halfwidth"])
            width = np.where(width > 0, width, 0.05 * np.abs(nominal))
            theta = nominal + 0.2 * width * rng.uniform(-1, 1, size=nominal.size)
            return np.tile(theta[:, None], (1, columns))
        if name in self.scalars and rows == 1:
            return np.full(shape, self.scalars[name])
        if name in ("q", "q0", "z") and rows == n:
            return self.state(columns)[:n]
        if name in ("x", "x_hat", "x_post", "x_prev", "q") and rows == 2 * n:
            return self.state(columns)
        if name[:2] in ("qs", "qm") and name[2:].isdigit() and rows == n:
            return self.reference(columns, shift=int(name[2:]))[0][:n]  # samples k, k+1, k+2
        if name == "x_d":
            return self.reference(columns)[0]
        if name == "qddot_d":
            return self.reference(columns)[1]
        if name in ("P", "P_post") and rows == columns:
            if self.P.shape == shape:
                return self.P
            A = rng.normal(scale=0.03, size=shape)           # another state's: SPD, P-sized
            return A @ A.T + 1e-3 * np.eye(rows)
        if name == "x_hat" and rows == 3 * n:                # [q; q̇; τ_ext]
            return np.vstack([self.state(columns), rng.normal(scale=0.05, size=(n, columns))])
        if name in ("S", "Q_t") and rows == columns:
            return np.eye(rows) + 0.1 * np.diag(rng.uniform(size=rows))
        if name in ("K_prev", "K") and shape == (n, 2 * n):
            return self.gain()
        if name in ("Kp", "Kd") and rows == n and columns % n == 0:
            K = self.gain()[:, :n] if name == "Kp" else self.gain()[:, n:]
            return np.tile(K, (1, columns // n))
        if name == "ctrl" and "ctrl" in layouts:
            return self.packed(layouts["ctrl"])
        if name == "s0" and "loop_state" in layouts:
            return self.packed(layouts["loop_state"])
        if name in ("v", "w", "W2"):  # standard normal; the Functions scale them
            return rng.normal(size=shape)
        if name == "tau_mo2":
            return rng.normal(scale=0.05, size=shape)
        return rng.normal(scale=0.1, size=shape)


def draws(manifest, fn_name, seed):
    """``N_DRAWS`` random argument lists of a manifest function."""
    rng = np.random.default_rng(seed)
    inputs = manifest["functions"][fn_name]["inputs"]
    for _ in range(N_DRAWS):
        draw = Draw(rng, manifest)
        yield [draw.value(port["name"], tuple(port["shape"])) for port in inputs]


def serialized(folder: Path, manifest: dict, fn_name: str) -> ca.Function:
    """The Function from the serialized bundle; a map/mapaccum the way the loader rebuilds it."""
    return loader.load_serialized(folder, fn_name, manifest)


def signature(fn: ca.Function) -> dict:
    """Names and shapes of a Function's ports, as the manifest records them."""
    def ports(count, name, sparsity):
        return [{"name": name(i), "shape": list(sparsity(i).shape)} for i in range(count)]

    return {"inputs": ports(fn.n_in(), fn.name_in, fn.sparsity_in),
            "outputs": ports(fn.n_out(), fn.name_out, fn.sparsity_out)}


def outputs(fn, args) -> list[np.ndarray]:
    out = fn.call([ca.DM(a) for a in args])
    return [np.array(v) for v in out]


def assert_same_outputs(name, reference, candidate, what):
    """Equal to 1e-12 of each output's scale; bit for bit where the reference is not finite.

    The thesis law (3.30) diverges on the Phantom, so a 1000-sample closed-loop chunk can
    end in inf/NaN. Past divergence any rounding difference is amplified without bound, so there
    the only meaningful criterion is exact agreement, which holds: the C is compiled with
    -std=c99 (no floating-point contraction) and runs the same IEEE operations as the VM.
    """
    for k, (ref, got) in enumerate(zip(reference, candidate, strict=True)):
        assert ref.shape == got.shape, f"{name} output {k} ({what}): shape"
        if not np.all(np.isfinite(ref)):
            assert np.isfinite(ref).any(), f"{name} output {k} ({what}): no finite value at all"
            assert np.array_equal(ref, got, equal_nan=True), \
                f"{name} output {k} ({what}): diverged run not reproduced exactly"
            continue
        scale = np.abs(ref).max(initial=0.0)
        err = np.abs(got - ref).max(initial=0.0)
        assert err <= RTOL * scale, \
            f"{name} output {k} ({what}): error {err:.3e}, scale {scale:.3e}"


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
    """CC points nowhere, a fresh empty cache, and the once-per-message warning memory reset."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setenv("ITOGEN_CACHE_DIR", str(cache))
    monkeypatch.delenv("ITOGEN_REQUIRE_COMPILED", raising=False)
    monkeypatch.setattr(loader, "_warned_fallback", set())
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
