"""Generated code: golden regeneration, determinism, manifest and C hygiene.

The rules are those of docs/model.md, "Regenerating generated/".
"""

from __future__ import annotations

import difflib
import filecmp
import hashlib
import json
import os
import re
import shutil
import subprocess
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import casadi as ca
import pytest

from itogen.symbolic.codegen import c_source, writer
from itogen.symbolic.codegen.committed import COMMITTED_MODELS, load_workspace

ROOT = Path(__file__).resolve().parents[2]
GENERATED = ROOT / "generated"
FIX = "run `itogen generate` and commit generated/"
CC = shutil.which("cc")
#: The only external symbols generated C may need: libm (docs/model.md: "needs only libm").
LIBM = {"sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp",
        "log", "log10", "sqrt", "pow", "fabs", "floor", "ceil", "fmod", "fmin", "fmax",
        "erf", "copysign", "expm1", "log1p", "hypot", "cbrt"}
ALLOCATION = re.compile(r"\b(malloc|calloc|realloc|free)\s*\(")


@pytest.fixture(scope="module")
def regenerated(committed_workspaces, tmp_path_factory) -> dict:
    """Each committed model generated once into a temp folder (generation takes ~1 s)."""
    root = tmp_path_factory.mktemp("regenerated")
    return {name: writer.generate_model(ws, root) for name, ws in committed_workspaces.items()}


def tree_diff(fresh: Path, committed: Path) -> str:
    """Which files differ between two folders, with the start of a unified diff of each."""
    fresh_names = {p.name for p in fresh.iterdir() if p.is_file()}
    committed_names = {p.name for p in committed.iterdir() if p.is_file()}
    both = sorted(fresh_names & committed_names)
    _, changed, errors = filecmp.cmpfiles(fresh, committed, both, shallow=False)
    lines = []
    for label, names in (("changed", changed + errors),
                         ("missing from generated/", sorted(fresh_names - committed_names)),
                         ("no longer generated", sorted(committed_names - fresh_names))):
        if names:
            lines.append(f"{label}: {', '.join(names)}")
    for name in changed:
        if name.endswith((".c", ".h", ".json")):
            old, new = (committed / name).read_text(), (fresh / name).read_text()
            diff = difflib.unified_diff(old.splitlines(), new.splitlines(),
                                        f"generated/{committed.name}/{name}",
                                        f"regenerated/{name}", lineterm="", n=1)
            lines.extend(list(diff)[:30])
    return "\n".join(lines)


@pytest.mark.parametrize("name", COMMITTED_MODELS)
def test_committed_generated_code_is_up_to_date(regenerated, name):
    committed = GENERATED / name
    assert committed.is_dir(), f"generated/{name} is missing; {FIX}"
    assert regenerated[name].name == name
    diff = tree_diff(regenerated[name], committed)
    assert not diff, f"generated/{name} is out of date; {FIX}\n{diff}"


@pytest.mark.parametrize("name", COMMITTED_MODELS)
def test_generation_is_deterministic(regenerated, tmp_path, name):
    """A fresh model object, generating over an existing folder with a stale file in it,
    gives the same bytes as the first generation."""
    stale = tmp_path / name / "stale.casadi"
    stale.parent.mkdir()
    stale.write_text("left over from a function that is not generated any more")
    second = writer.generate_model(load_workspace(name), tmp_path)
    assert not stale.exists()
    diff = tree_diff(second, regenerated[name])
    assert not diff, f"two generations of {name} differ:\n{diff}"


@pytest.fixture
def committed_copy(tmp_path) -> Path:
    """A copy of generated/phantom_omni under tmp_path/root."""
    shutil.copytree(GENERATED / "phantom_omni", tmp_path / "root" / "phantom_omni")
    return tmp_path / "root"


def test_check_model_detects_a_changed_file(committed_workspaces, committed_copy):
    model = committed_workspaces["phantom_omni"]
    result = writer.check_model(model, committed_copy)
    assert result.ok and "up to date" in result.summary(), result.summary()
    path = committed_copy / "phantom_omni" / "dynamics.c"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    result = writer.check_model(model, committed_copy)
    assert not result.ok
    assert result.changed == ["dynamics.c"] and not result.missing and not result.extra
    assert "dynamics.c" in result.summary()


def test_check_model_detects_missing_and_extra_files(committed_workspaces, committed_copy):
    folder = committed_copy / "phantom_omni"
    (folder / "functions.casadi.bz2").unlink()
    (folder / "retired.c").write_text("/* a function that is no longer generated */\n")
    (folder / "NOTES.txt").write_text("not a generated file kind; ignored\n")
    result = writer.check_model(committed_workspaces["phantom_omni"], committed_copy)
    assert result.missing == ["functions.casadi.bz2"]
    assert result.extra == ["retired.c"]
    assert result.changed == []


def test_check_model_on_absent_folder_reports_everything_missing(committed_workspaces,
                                                                   tmp_path):
    result = writer.check_model(committed_workspaces["phantom_omni"], tmp_path)
    assert not result.ok and "manifest.json" in result.missing and "dynamics.c" in result.missing


def c_sources(folder: Path) -> list[Path]:
    return sorted(folder.glob("*.c"))


def compile_strict(sources: list[Path], out: Path) -> dict[Path, subprocess.CompletedProcess]:
    """``cc -std=c99 -Wall -Wextra -Werror -c`` each source, as many at once as there are CPUs."""
    def run(source):
        return subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-c", str(source),
                               "-o", str(out / f"{source.stem}.o")], capture_output=True, text=True)

    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        return dict(zip(sources, pool.map(run, sources), strict=True))


@pytest.mark.skipif(CC is None, reason="no C compiler")
@pytest.mark.parametrize("name", COMMITTED_MODELS)
def test_generated_c_compiles_strictly_needs_only_libm_and_exports_prefixed(tmp_path, name):
    """Every source compiles with -Wall -Wextra -Werror, calls nothing but libm and the
    model's kernels.c, and exports only itogen_<model>_ symbols."""
    sources = c_sources(GENERATED / name)
    assert sources, f"no C sources in generated/{name}"
    built = compile_strict(sources, tmp_path)
    kernels = tmp_path / "kernels.o"               # what several groups' files call
    shared = set()
    if kernels.is_file() and shutil.which("nm"):
        nm = subprocess.run(["nm", "-g", "--defined-only", str(kernels)], capture_output=True,
                            text=True, check=True)
        shared = {line.split()[-1] for line in nm.stdout.splitlines() if line.strip()}
    for source, proc in built.items():
        assert proc.returncode == 0, f"{source.name} does not compile:\n{proc.stderr}"
        obj = tmp_path / f"{source.stem}.o"
        if shutil.which("nm"):
            nm = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True, check=True)
            undefined = {line.split()[-1] for line in nm.stdout.splitlines() if line.strip()}
            assert undefined <= LIBM | shared, \
                f"{source.name} needs more than libm and kernels.c: {undefined - LIBM - shared}"
            # everything it defines for a linker starts with itogen_<model>_: two robots'
            # code links into one program
            nm = subprocess.run(["nm", "-g", "--defined-only", str(obj)], capture_output=True,
                                text=True, check=True)
            exported = {line.split()[-1] for line in nm.stdout.splitlines() if line.strip()}
            assert exported and all(e.startswith(f"itogen_{name}_") for e in exported), \
                sorted(e for e in exported if not e.startswith(f"itogen_{name}_"))


@pytest.mark.parametrize("name", COMMITTED_MODELS)
def test_generated_c_allocates_nothing_and_says_generated(name):
    for path in [*c_sources(GENERATED / name), *sorted((GENERATED / name).glob("*.h"))]:
        text = path.read_text()
        calls = ALLOCATION.findall(text)
        assert not calls, f"{path.name} calls {sorted(set(calls))}"
        assert text.startswith(c_source.NOTICE) and "do not edit" in c_source.NOTICE


@pytest.mark.parametrize("name", COMMITTED_MODELS)
def test_manifest_lists_files_version_and_signatures(committed_models, committed_functions, name):
    folder = GENERATED / name
    manifest = json.loads((folder / "manifest.json").read_text())
    model = committed_models[name]
    on_disk = {p.name for p in folder.iterdir() if p.is_file() and p.name != "manifest.json"}
    assert set(manifest["files"]) == on_disk
    for file, digest in manifest["files"].items():
        assert hashlib.sha256((folder / file).read_bytes()).hexdigest() == digest, file
    assert manifest["casadi_version"] == ca.__version__
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert f"casadi=={manifest['casadi_version']}" in pyproject["project"]["dependencies"]
    assert manifest["model"] == name and manifest["model_hash"] == model.model_hash
    assert manifest["n"] == model.n and manifest["theta_names"] == list(model.param_names)
    assert manifest["theta_nominal"] == model.param_nominal.tolist()
    functions = manifest["functions"]
    assert set(functions) == set(committed_functions[name])
    assert {"M", "N", "psi", "psi_jac"} <= set(functions)
    compiled_groups = set()
    bundle = manifest["serialized"]
    assert bundle["file"] == "functions.casadi.bz2" and bundle["file"] in on_disk
    assert len(set(bundle["functions"])) == len(bundle["functions"])
    for fn_name, info in functions.items():
        fn = committed_functions[name][fn_name]
        assert signature(fn) == {k: info[k] for k in ("inputs", "outputs")}, fn_name
        names_in = [port["name"] for port in info["inputs"]]
        assert "theta" not in names_in or names_in[-1] == "theta", f"{fn_name}: θ not last"
        if info.get("fallback", {}).get("kind") == "none":   # compiled only, by design
            assert fn_name not in bundle["functions"]
        else:
            stem = info["fallback"]["base"] if "fallback" in info else fn_name
            assert stem in bundle["functions"], f"{fn_name}: {stem} not serialized"
        if info.get("compiled", True):   # flat and structured instruction counts recorded
            # (zero only for a structurally zero function: friction_jac without friction)
            floor = 0 if fn.is_a("SXFunction") and fn.nnz_out() == 0 else 1
            assert info["n_instructions"] >= floor
            assert info["n_instructions_structured"] >= floor
        if info.get("compiled", True):
            compiled_groups.add(info["group"])
            header = (folder / f"{info['group']}.h").read_text()
            symbol = manifest["symbol_prefix"] + fn_name       # itogen_<model>_<function>
            assert re.search(rf"\bint {re.escape(symbol)}\(const casadi_real\*\* arg", header), \
                f"{symbol} is not a C symbol of {info['group']}.h"
    assert {f for f in on_disk if ".casadi" in f} == {"functions.casadi.bz2"}
    kernels = manifest["kernels"]        # one file of what several groups call, if any
    assert {f"{g}.c" for g in compiled_groups} | ({kernels["file"]} if kernels else set()) == {
        f for f in on_disk if f.endswith(".c")}
    if kernels:
        header = (folder / "kernels.h").read_text()
        assert all(re.search(rf"\bint {manifest['symbol_prefix']}k_{k}\(const casadi_real", header)
                   for k in kernels["functions"])
    assert {f"{g}.h" for g in compiled_groups} | ({"kernels.h"} if kernels else set()) == {
        f for f in on_disk if f.endswith(".h")}


def signature(fn: ca.Function) -> dict:
    """Names and shapes of a Function's ports, as the manifest records them."""
    def ports(count, name, sparsity):
        return [{"name": name(i), "shape": list(sparsity(i).shape)} for i in range(count)]

    return {"inputs": ports(fn.n_in(), fn.name_in, fn.sparsity_in),
            "outputs": ports(fn.n_out(), fn.name_out, fn.sparsity_out)}


def test_generation_reports_every_stage_and_ends_at_its_total(tmp_path):
    """`generate` ran 10–20 s with no output. Each stage is now one step of a bar: building
    and counting each capability, writing each group's C, the bundle; the bar ends at its
    total, and the bytes are those of a silent run."""
    import io

    from itogen.runtime.core.progress import Progress
    from itogen.symbolic.codegen.groups import GENERATORS
    from itogen.symbolic.codegen.workspace import Workspace
    from tests.helpers import Recorder

    ws = load_workspace("planar_arm_2")
    record = Recorder()
    folder = writer.generate_model(ws, tmp_path / "a", steps=record)
    generators = [g.__module__.rsplit(".", 1)[-1] for g in GENERATORS]
    groups = json.loads((folder / "manifest.json").read_text())["groups"]
    assert record.plans[-1] == record.done == 2 * len(generators) + len(groups) + 1
    for name in generators:
        assert f"building {name}" in record.names and (
            f"counting instructions of {name}" in record.names)
    for group in groups:
        assert f"writing {group}.c" in record.names
    assert record.names[-1].startswith("serializing")
    stream = io.StringIO()
    with Progress(1, "generating planar_arm_2", stream=stream, terminal=True) as bar:
        drawn = writer.generate_model(Workspace(ws.model, ws.options), tmp_path / "b",
                                       steps=bar)
    last = stream.getvalue().rstrip().rsplit("\r", 1)[-1]
    assert f"{record.done}/{record.done}" in last, last
    _, mismatch, errors = filecmp.cmpfiles(folder, drawn, [p.name for p in folder.iterdir()],
                                           shallow=False)
    assert not mismatch and not errors
