"""``itogen bench``'s flat baseline: the Phantom's control_step_lyapunov and closed loop as
generated before the restructuring README "Regenerating" describes (every kernel inlined, Φ by
AD through the RK4 step), compiled and timed in the same run as the generated (structured)
form."""

from __future__ import annotations

import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from itogen.runtime.bench.c_calls import c_loop_ns, compile_objects, instructions_per_call
from itogen.runtime.control.c_example import MAKEFILE, write_c_example
from itogen.runtime.control.simulate import run_seed
from itogen.runtime.core.compile import compiler, source_flags
from itogen.runtime.core.loader import load
from itogen.runtime.core.scenario import load_scenario

#: The law and the C file of the compared step and loop.
LAW, GROUP = "lyapunov", "control_lyapunov"
#: The Phantom's groups the bench runs, compiled on load (any other on first use): a cold
#: cache compiles 4 s of C for them instead of 13 s for every eager group.
PHANTOM_GROUPS = ("control_lyapunov", "dynamics")
#: Samples a c-example of the step replays in its ``--bench`` loop, cycling through them.
EXAMPLE_SAMPLES = 2000


def _write_flat(folder: Path, prefix: str) -> tuple[int, str]:
    """The flat step and closed loop generated into the c-example ``folder`` as
    ``control_lyapunov.c/.h`` (the structured code's symbol prefix, so the example's law.h
    holds), without the structured kernels.c it does not call; the step's SX instructions and
    the loop's name."""
    import casadi as ca

    from itogen.symbolic.codegen.c_source import NOTICE, finish_source, prefix_symbols
    from itogen.symbolic.codegen.workspace import GenerateOptions, Workspace
    from itogen.symbolic.control import closed_loop, control_step
    from itogen.symbolic.dynamics.models import load_model

    ws = Workspace(load_model("phantom_omni"), GenerateOptions(ekf_scheme="rk4-exact"), flat=True)
    step = control_step.control_step_function(ws, LAW)
    sim = closed_loop.closed_loop_sim_function(ws, LAW)
    cg = ca.CodeGenerator(f"{GROUP}.c", {"with_header": True, "prefix": prefix + GROUP})
    cg.add(step)
    cg.add(sim)
    cg.generate(str(folder) + "/")
    for suffix in (".c", ".h"):
        path = folder / f"{GROUP}{suffix}"
        path.write_text(NOTICE + finish_source(prefix_symbols(
            path.read_text(), [step.name(), sim.name()], prefix)))
        (folder / f"kernels{suffix}").unlink(missing_ok=True)
    (folder / "Makefile").write_text(MAKEFILE.format(source=f"{GROUP}.c"))  # if no objects
    return int(step.n_instructions()), sim.name()


def _loop_rates(gen, flat_library: Path, name: str, samples: int) -> dict:
    """Closed-loop samples per second of the structured model and of a copy of it whose
    ``name`` runs from the flat library (the second seed of each, the first warms up)."""
    import casadi as ca

    sc = load_scenario("test-a")
    sc.data["duration"] = samples * sc.data["dt"]
    flat_gen = load("phantom_omni", groups=PHANTOM_GROUPS)
    flat_gen._functions[name] = ca.external(gen.symbol(name), str(flat_library))
    flat_gen._libraries[name] = flat_library
    out = {}
    for key, g in (("flat", flat_gen), ("structured", gen)):
        run_seed(g, sc, LAW, 0)
        t = time.perf_counter()
        run_seed(g, sc, LAW, 1)
        out[f"{key}_closed_loop_samples_per_s"] = sc.n_samples / (time.perf_counter() - t)
    return out


def _machine_instructions(gen, flat: Path, structured: Path, objects: dict, name: str
                          ) -> dict:
    """Valgrind's instructions per control step and per closed-loop sample of both forms
    (``objects``: each form's, by key)."""
    out = {}
    for key, folder in (("flat", flat), ("structured", structured)):
        out[f"{key}_control_step_machine_instructions"] = instructions_per_call(
            folder, GROUP, f"control_step_{LAW}", objects=objects[key])
        per_chunk = instructions_per_call(folder, GROUP, name, objects=objects[key])
        out[f"{key}_closed_loop_machine_instructions_per_sample"] = (
            None if per_chunk is None else per_chunk / gen.manifest["layouts"]["chunk"])
    return out


def _step_ns(folders: dict, objects: dict, steps: int, repeats: int) -> dict:
    """ns per step of each form's c-example in the C loop, timed in turn (one run of each
    per round, so that a load that comes and goes on a shared machine weighs on both
    alike); the median round of each."""
    rounds = [{key: c_loop_ns(folder, steps, 1, objects=objects[key])
               for key, folder in folders.items()} for _ in range(repeats)]
    return {f"{key}_control_step_ns": statistics.median(r[key] for r in rounds)
            for key in folders}


def _flat_library(flat: Path, out: Path) -> Path:
    """The flat C as a shared library, compiled as the loader compiles the structured form's
    (:func:`~runtime.core.compile.source_flags`: -O3 and -march=native here), so that the
    closed loops compare code, not flags."""
    subprocess.run([compiler() or "cc", *source_flags(flat, f"{GROUP}.c"), "-shared", "-o",
                    str(out), str(flat / f"{GROUP}.c"), "-lm"], check=True,
                   capture_output=True)
    return out


def flat_baseline(steps: int, repeats: int, samples: int, *,
                  structured: Path | None = None) -> dict:
    """The Phantom's control_step_lyapunov and closed loop in their pre-issue-9 flat form,
    beside the structured form, compiled and timed in this run: SX and machine instructions,
    C bytes, ns per step in the C loop and closed-loop samples per second. ``structured``:
    the generated step's c-example folder if one is at hand (else one is written; the flat
    one replays as many samples)."""
    gen = load("phantom_omni", groups=PHANTOM_GROUPS)
    with tempfile.TemporaryDirectory(prefix="itogen-flat-") as tmp:
        tmp = Path(tmp)
        if structured is None:
            structured = write_c_example(tmp / "structured", law=LAW, samples=EXAMPLE_SAMPLES)
        replayed = len((structured / "inputs.txt").read_text().splitlines())
        flat = write_c_example(tmp / "flat", law=LAW, samples=replayed)
        flat_instructions, name = _write_flat(flat, gen.manifest["symbol_prefix"])
        objects = {key: compile_objects(folder, (GROUP,), folder).get(GROUP)
                   for key, folder in (("flat", flat), ("structured", structured))}
        out = {"flat_instructions": flat_instructions,
               "structured_flat_instructions":
                   gen.manifest["functions"][f"control_step_{LAW}"]["n_instructions"],
               "flat_c_bytes": (flat / f"{GROUP}.c").stat().st_size,
               "structured_c_bytes": (structured / f"{GROUP}.c").stat().st_size,
               "structured_kernels_c_bytes": (structured / "kernels.c").stat().st_size,
               **_step_ns({"flat": flat, "structured": structured}, objects, steps, repeats)}
        out |= _loop_rates(gen, _flat_library(flat, tmp / "flat.so"), name, samples)
        out |= _machine_instructions(gen, flat, structured, objects, name)
    out["control_step_ratio_structured_to_flat"] = (out["structured_control_step_ns"]
                                                    / out["flat_control_step_ns"])
    out["closed_loop_ratio_structured_to_flat"] = (out["structured_closed_loop_samples_per_s"]
                                                   / out["flat_closed_loop_samples_per_s"])
    return out
