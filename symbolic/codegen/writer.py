"""Write a model's CasADi Functions to ``generated/<model>/`` (docs/model.md, "Regenerating
generated/").

Per function group one C source and header (CasADi CodeGenerator), per function a serialized
``.casadi`` file, and ``manifest.json`` with the model hash, the casadi version, every
function's signature and the sha256 of every file. Identical input gives identical bytes.
"""

from __future__ import annotations

import filecmp
import hashlib
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from itogen.symbolic.codegen.c_source import NOTICE, finish_source, prefix_symbols, symbol_prefix
from itogen.symbolic.codegen.groups import (
    GENERATORS,
    LAZY_GROUPS,
    flat_instruction_counts,
    function_groups,
    layouts,
)
from itogen.symbolic.codegen.kernels_c import KERNELS, call_shared, shared_kernels, write_kernels
from itogen.symbolic.codegen.workspace import Workspace
from itogen.symbolic.messages import NamesParameters
from itogen.symbolic.progress import Silent, Steps

MANIFEST = "manifest.json"
#: 3: σ_w one per joint in ``ctrl``, friction taken implicitly, the L-stable EKF prediction;
#: 4: every exported C symbol carries the model's ``symbol_prefix`` (:func:`symbol_prefix`).
MANIFEST_FORMAT = 4
#: The file kinds a generated folder holds; anything else there is left alone.
OWNED_SUFFIXES = (".c", ".h", ".casadi", ".bz2", ".json")


def _signature(fn: ca.Function, n_flat: int | None) -> dict:
    def ports(count, name, sparsity):
        return [{"name": name(i), "shape": list(sparsity(i).shape)} for i in range(count)]

    sig = {"inputs": ports(fn.n_in(), fn.name_in, fn.sparsity_in),
           "outputs": ports(fn.n_out(), fn.name_out, fn.sparsity_out)}
    if n_flat is not None:
        sig["n_instructions"] = n_flat
        sig["n_instructions_structured"] = int(fn.n_instructions())
        sig["calls"] = sorted({f.name() for f in fn.find_functions()}) if fn.is_a(
            "SXFunction") else []
    return sig


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def generate_model(ws: Workspace, out_root: str | Path, *, steps: Steps | None = None) -> Path:
    """Generate ``out_root/<model.name>/`` for the workspace's model and return that folder.

    Files are written to a temporary folder first, so a failure leaves the old ones intact.
    ``steps`` is told each stage: building each capability's Functions, counting their flat
    instructions, writing each group's C, the serialized bundle.
    """
    out = Path(out_root) / ws.model.name
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".itogen-", dir=out.parent) as tmp:
        fresh = _write_folder(ws, Path(tmp), steps or Silent())
        for old in out.iterdir():
            if old.is_file() and old.suffix in OWNED_SUFFIXES:
                old.unlink()
        for new in fresh.iterdir():
            os.replace(new, out / new.name)
    return out


#: The one serialized file: every base Function in one CasADi stream, so a kernel that
#: several composites call is stored once (the stream shares repeated objects). CasADi's
#: text stream spells each byte as two letters a–p and is three-quarters zeros, so the file
#: holds the bytes, bzip2-compressed (17× smaller for the Phantom; bzip2 has no timestamp,
#: so identical input gives identical bytes).
BUNDLE = "functions.casadi.bz2"


def pack_stream(text: str) -> bytes:
    """CasADi's serialized text → bzip2 of its bytes (see :data:`BUNDLE`)."""
    import bz2

    import numpy as np

    letters = np.frombuffer(text.encode("ascii"), dtype=np.uint8) - ord("a")
    if letters.size % 2 or np.any(letters > 15):
        raise ValueError("not a CasADi serialization stream (letters a–p in pairs)")
    return bz2.compress((letters[0::2] * 16 + letters[1::2]).astype(np.uint8).tobytes(), 9)


def _write_folder(ws: Workspace, out: Path, steps: Steps) -> Path:
    model = ws.model
    functions = {}
    generators = len(GENERATORS)
    steps.remaining(2 * generators + 1)         # the groups' count is known once built
    groups = function_groups(ws, steps)
    steps.remaining(generators + len(groups) + 1)
    counts = flat_instruction_counts(ws, steps)
    serialized: dict[str, ca.Function] = {}
    prefix = symbol_prefix(model.name)
    kernels = shared_kernels(groups)
    if kernels:
        steps.running(f"writing {KERNELS}.c")
        write_kernels(kernels, out, prefix + "k_", lambda text, names, p: NOTICE + finish_source(
            prefix_symbols(text, names, p)))
    for group, entries in groups.items():
        steps.running(f"writing {group}.c")
        cg = ca.CodeGenerator(f"{group}.c", {"with_header": True, "prefix": prefix + group})
        for entry in entries:
            fn = entry.fn
            info = {"group": group, "compiled": entry.compiled,
                    **_signature(fn, counts.get(fn.name()) if entry.compiled else None)}
            if entry.compiled:
                cg.add(fn)
            if entry.base is not None:
                serialized.setdefault(entry.base.name(), entry.base)
            elif entry.fallback is None:
                serialized.setdefault(fn.name(), fn)
            if entry.fallback is not None:
                info["fallback"] = entry.manifest_fallback()
            functions[fn.name()] = info
        if any(entry.compiled for entry in entries):
            cg.generate(str(out) + "/")
            exported = [e.fn.name() for e in entries if e.compiled]
            for suffix in (".c", ".h"):
                path = out / f"{group}{suffix}"
                text = prefix_symbols(path.read_text(), exported, prefix)
                if suffix == ".c":
                    text = call_shared(text, kernels, prefix + "k_")
                path.write_text(NOTICE + finish_source(text))
        steps.step()
    steps.running(f"serializing {len(serialized)} Functions")
    stream = ca.StringSerializer()
    stream.pack(list(serialized.values()))
    (out / BUNDLE).write_bytes(pack_stream(stream.encode()))
    steps.step()
    files = {p.name: _sha256(p) for p in sorted(out.iterdir())
             if p.is_file() and p.suffix in OWNED_SUFFIXES and p.name != MANIFEST}
    manifest = {
        "format": MANIFEST_FORMAT,
        "model": model.name,
        "description": model.description,
        "model_hash": model.model_hash,
        "casadi_version": ca.__version__,
        "n": model.n,
        "theta_names": list(model.param_names),
        "theta_nominal": model.param_nominal.tolist(),
        "theta_halfwidth": model.param_halfwidth.tolist(),
        "q_lower": model.q_lower.tolist(),
        "q_upper": model.q_upper.tolist(),
        "groups": sorted(groups),
        "lazy_groups": [g for g in LAZY_GROUPS if g in groups],
        "layouts": layouts(ws),
        **model.manifest_extra,
        "symbol_prefix": prefix,
        # the kernels several groups call, in kernels.c once; every group's library links it
        "kernels": {"file": f"{KERNELS}.c", "functions": list(kernels)} if kernels else None,
        "functions": functions,
        "serialized": {"file": BUNDLE, "functions": list(serialized)},
        "files": files,
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return out


class OutFolderError(NamesParameters, FileNotFoundError):
    """The folder to check generated code in is missing or a file (one line)."""


@dataclass
class CheckResult:
    """What differs between a committed generated folder and a fresh regeneration."""

    model: str
    folder: Path
    changed: list[str]
    missing: list[str]
    extra: list[str]

    @property
    def ok(self) -> bool:
        return not (self.changed or self.missing or self.extra)

    def summary(self) -> str:
        if self.ok:
            return f"{self.folder}: up to date"
        if not self.folder.is_dir():
            return (f"{self.folder}: no such folder (not generated here; "
                    f"{len(self.missing)} files to write)")
        parts = [f"{label} {', '.join(names)}" for label, names in
                 (("changed:", self.changed), ("missing:", self.missing),
                  ("not generated any more:", self.extra)) if names]
        return f"{self.folder}: " + "; ".join(parts)


def check_model(ws: Workspace, out_root: str | Path, *,
                steps: Steps | None = None) -> CheckResult:
    """Regenerate into a temporary folder and compare byte for byte with ``out_root``.

    An ``out_root`` that is not a folder is refused (FileNotFoundError, NotADirectoryError:
    one line for the CLI) before anything is generated.
    """
    model = ws.model
    root = Path(out_root)
    if root.exists() and not root.is_dir():
        raise OutFolderError.naming(f"{{out_root}} {root} is a file, not the folder that holds "
                                    "the generated models")
    if not root.exists() and root == Path("generated"):
        raise OutFolderError.naming(
            f"there is no generated/ folder in {Path.cwd()}: run `itogen generate --check` in "
            "the repository's root, or pass {out_root} DIR, the folder that holds the generated "
            "models")
    if not root.exists():
        raise OutFolderError.naming(f"{{out_root}} {root}: no such folder; pass the folder that "
                                    f"holds {model.name}/ (or drop {{check}} to generate into "
                                    "it)")
    committed = root / model.name
    with tempfile.TemporaryDirectory(prefix="itogen-check-") as tmp:
        fresh = generate_model(ws, tmp, steps=steps)
        new = {p.name for p in fresh.iterdir()}
        old = ({p.name for p in committed.iterdir() if p.suffix in OWNED_SUFFIXES}
               if committed.is_dir() else set())
        both = sorted(new & old)
        _, mismatch, errors = filecmp.cmpfiles(fresh, committed, both, shallow=False)
        return CheckResult(model=model.name, folder=committed,
                           changed=sorted(mismatch + errors), missing=sorted(new - old),
                           extra=sorted(old - new))

