"""``itogen bench``: how fast the generated code runs, each figure the median of repeats and
each beside its baseline measured in the same run (machines are shared: compare ratios).
What each key of the result holds: :mod:`runtime.bench.figures`."""

from __future__ import annotations

import os
import platform
import shutil
import statistics
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from itogen.runtime.bench.baseline import EXAMPLE_SAMPLES, PHANTOM_GROUPS
from itogen.runtime.bench.c_calls import c_loop_ns, compile_objects
from itogen.runtime.bench.scaling import cold_compile, run_scaling
from itogen.runtime.control import reference_numpy
from itogen.runtime.control.c_example import CFLAGS, write_c_example
from itogen.runtime.control.simulate import run_seed
from itogen.runtime.core.compile import COMPILE_FLAGS, cache_dir, compiler
from itogen.runtime.core.loader import load
from itogen.runtime.core.progress import Progress
from itogen.runtime.core.scenario import load_scenario


def _median(fn, repeats: int) -> float:
    return statistics.median(fn() for _ in range(repeats))


def _step_inputs(gen, scenario):
    run = run_seed(gen, scenario, "lyapunov", 0)
    from itogen.runtime.control.simulate import initial_state

    s0 = initial_state(gen, scenario, run.x_d[:, 0])
    parts, k = {}, 0
    for name, size in gen.manifest["layouts"]["loop_state"]:
        parts[name] = s0[k:k + size]
        k += size
    n = gen.n
    ctrl = scenario.ctrl_vector(gen.manifest["layouts"]["ctrl"], n)
    return [run.z[:, 0], parts["x_hat"], parts["P"].reshape(2 * n, 2 * n, order="F"),
            parts["aux"], run.x_d[:, 0], run.qddot_d[:, 0], parts["tau_prev"],
            parts["K_prev"].reshape(n, 2 * n, order="F"), ctrl, gen.theta_nominal]


def python_vm_call_us(gen, scenario, calls: int, repeats: int) -> float:
    """µs per call of the same step as a CasADi Function from Python (DM conversion included)."""
    fn, args = gen.control_step_lyapunov, _step_inputs(gen, scenario)

    def once():
        t = time.perf_counter()
        for _ in range(calls):
            fn(*args)
        return (time.perf_counter() - t) / calls * 1e6

    return _median(once, repeats)


def numpy_step_us(gen, scenario, calls: int, repeats: int) -> float:
    """µs per call of the plain-numpy reference step (runtime.control.reference_numpy)."""
    args = _step_inputs(gen, scenario)

    def once():
        t = time.perf_counter()
        for _ in range(calls):
            reference_numpy.control_step_lyapunov(*args)
        return (time.perf_counter() - t) / calls * 1e6

    return _median(once, repeats)


def closed_loop_rates(gen, scenario, seeds: int, repeats: int) -> tuple[float, float]:
    """Samples per second of the generated closed loop: one core, and all cores (threads,
    one ctypes caller each; the C runs without the GIL)."""
    samples = scenario.n_samples

    def serial():
        t = time.perf_counter()
        for k in range(seeds):
            run_seed(gen, scenario, "lyapunov", k)
        return seeds * samples / (time.perf_counter() - t)

    def parallel():
        cores = os.cpu_count() or 1
        per = max(1, seeds // cores) * 2
        # separate ctypes work buffers
        gens = [load(gen.name, groups=PHANTOM_GROUPS) for _ in range(cores)]
        threads = [threading.Thread(target=lambda g=g: [run_seed(g, scenario, "lyapunov", k)
                                                        for k in range(per)])
                   for g in gens]
        t = time.perf_counter()
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        return cores * per * samples / (time.perf_counter() - t)

    return _median(serial, repeats), _median(parallel, repeats)


def python_loop_rate(gen, scenario, samples: int) -> float:
    """Samples per second of a Python loop: compiled control step + numpy plant per sample."""
    sc = _short(scenario, samples)
    t = time.perf_counter()
    reference_numpy.python_loop_run(gen, sc, seed=0)
    return samples / (time.perf_counter() - t)


def _short(scenario, samples):
    import copy

    sc = copy.deepcopy(scenario)
    sc.data["duration"] = samples * sc.data["dt"]
    return sc


def mle_rates(gen, samples: int, repeats: int) -> tuple[float, float]:
    """``ls`` samples per second on an in-memory record, and IPOPT seconds on the same."""
    from itogen.runtime.core.records import simulate_record
    from itogen.runtime.estimation.estimate import estimate

    record = simulate_record(gen, load_scenario("ch6-long", kind="ch6"), samples=samples,
                             seed=0)

    def ls():
        t = time.perf_counter()
        estimate(gen, record, method="ls")
        return samples / (time.perf_counter() - t)

    def nlp():
        t = time.perf_counter()
        estimate(gen, record, method="nlp")
        return time.perf_counter() - t

    return _median(ls, repeats), _median(nlp, repeats)


def generate_and_compile_seconds() -> tuple[float, float, float]:
    """Seconds to generate every function of the Phantom model, to compile it cold on first
    load (into an empty cache folder of its own), then to compile its lazily compiled groups
    (Chapter 5, estimation, force) too."""
    from itogen.symbolic.codegen.committed import load_workspace
    from itogen.symbolic.codegen.writer import generate_model

    with tempfile.TemporaryDirectory(prefix="itogen-bench-") as tmp:
        t = time.perf_counter()
        folder = generate_model(load_workspace("phantom_omni"), Path(tmp) / "gen")
        generate = time.perf_counter() - t
        _, first_load, lazy = cold_compile(folder, Path(tmp) / "cache", lazy=True)
    return generate, first_load, lazy


def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cc = compiler()
    version = (subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
               .splitlines()[0] if cc else None)
    return {"cpu": cpu, "cores": os.cpu_count(), "compiler": version,
            "loader_flags": " ".join(COMPILE_FLAGS), "c_example_flags": CFLAGS,
            "casadi": ca.__version__, "numpy": np.__version__, "python": platform.python_version(),
            "cache_dir": str(cache_dir()), "make": shutil.which("make") is not None}


#: The machine where goals stated "here" are re-measured runs about this much slower.
SLOWER_MACHINE_FACTOR = 3.0
#: Our call from Python against Pinocchio's, as a ratio of times in one run: the goals.
PINOCCHIO_RATIO_GOALS = {"psi_to_aba_python": 0.4, "M_to_crba_python": 0.6,
                         "psi_jac_to_aba_derivatives_python": 0.5,
                         "regressor_to_pin_regressor_python": 1.0}


def committed_bytes(name: str) -> int:
    """Bytes of a committed generated folder."""
    from itogen.runtime.core.folders import resolve_folder

    return sum(p.stat().st_size for p in resolve_folder(name).iterdir() if p.is_file())


@dataclass(frozen=True)
class RunLengths:
    """How long each section of :func:`run_bench` runs: repeats of each figure, C steps,
    calls from Python, closed-loop seeds, Python-loop and MLE samples."""

    repeats: int
    steps: int
    vm_calls: int
    numpy_calls: int
    seeds: int
    python_samples: int
    mle_samples: int
    mle_repeats: int


FULL = RunLengths(repeats=5, steps=1_000_000, vm_calls=2000, numpy_calls=1000, seeds=4,
                  python_samples=3000, mle_samples=1_000_000, mle_repeats=3)
QUICK = RunLengths(repeats=3, steps=200_000, vm_calls=500, numpy_calls=200, seeds=2,
                   python_samples=1000, mle_samples=200_000, mle_repeats=2)


def _phantom_figures(lengths: RunLengths, example: Path, objects: list[str] | None,
                     bar: Progress) -> dict:
    """The Phantom's step (C loop of the c-example ``example``, built from ``objects``;
    from Python; numpy), its closed loop (one core, all cores, a Python loop) and the MLE on
    a simulated record."""
    gen = load("phantom_omni", groups=PHANTOM_GROUPS)
    scenario = load_scenario("test-a")
    repeats = lengths.repeats
    out = {"control_step_ns": c_loop_ns(example, lengths.steps, repeats, objects=objects),
           "control_step_steps": lengths.steps,
           "python_vm_call_us": python_vm_call_us(gen, scenario, lengths.vm_calls, repeats),
           "numpy_step_us": numpy_step_us(gen, scenario, lengths.numpy_calls, repeats)}
    bar.step("control step")
    one, many = closed_loop_rates(gen, scenario, lengths.seeds, repeats)
    python_loop = python_loop_rate(gen, scenario, lengths.python_samples)
    out |= {"closed_loop_samples_per_s": one, "closed_loop_samples_per_s_parallel": many,
            "python_loop_samples_per_s": python_loop,
            "closed_loop_vs_python_loop": one / python_loop}
    bar.step("closed loop")
    out["mle_samples"] = lengths.mle_samples
    out["mle_samples_per_s"], out["nlp_seconds"] = mle_rates(gen, lengths.mle_samples,
                                                             lengths.mle_repeats)
    bar.step("estimation")
    out["phantom_folder_bytes"] = committed_bytes("phantom_omni")
    out["control_step_lyapunov_instructions"] = (
        gen.manifest["functions"]["control_step_lyapunov"]["n_instructions"])
    return out


def run_bench(*, quick: bool = False, progress: bool = True, scaling: bool = True,
              planar=None) -> dict:
    """Every figure of the benchmark as one JSON-ready dict (its keys:
    :mod:`runtime.bench.figures`). ``quick``: :data:`QUICK`'s lengths, no cold compile of the
    Phantom (its three figures are left out), and the quick scaling section; ``planar``: the
    scaling section's planar arms (:func:`runtime.bench.scaling.run_scaling` takes them)."""
    lengths = QUICK if quick else FULL
    bar = Progress(7, "bench", enabled=progress)
    with tempfile.TemporaryDirectory(prefix="itogen-bench-") as tmp:
        # One c-example of the step, timed here and beside the flat form in the scaling
        # section: its kernels.c alone takes 4 s to compile.
        example = write_c_example(Path(tmp) / "c", law="lyapunov", samples=EXAMPLE_SAMPLES)
        objects = compile_objects(example, ("control_lyapunov",), example)
        result: dict = {"quick": quick,
                        **_phantom_figures(lengths, example, objects.get("control_lyapunov"),
                                           bar)}
        if not quick:
            (result["generate_seconds"], result["compile_seconds"],
             result["lazy_compile_seconds"]) = generate_and_compile_seconds()
        bar.step("generate + compile")
        if scaling:
            result["scaling"] = run_scaling(quick=quick, planar=planar,
                                            structured_example=example)
        bar.step("scaling")
    result["machine"] = machine()
    bar.step("machine")
    result["goals"] = _goals(result)
    bar.step("done")
    return result


def _goals(r: dict) -> dict:
    """Each goal of the performance issues: met or not, from this run's numbers. Goals in
    seconds stated for the slower re-measuring machine are checked as this machine's figure
    × SLOWER_MACHINE_FACTOR."""
    def met(value, ok):
        return None if value is None else bool(ok(value))

    gc = (None if r.get("generate_seconds") is None
          else r["generate_seconds"] + r["compile_seconds"])
    goals = {
        "control_step_ns <= 200": met(r["control_step_ns"], lambda v: v <= 200),
        "closed_loop >= 1e6 samples/s": met(r["closed_loop_samples_per_s"], lambda v: v >= 1e6),
        "closed_loop >= 300x python loop": met(r.get("closed_loop_vs_python_loop"),
                                               lambda v: v >= 300),
        "mle >= 5e6 samples/s": met(r["mle_samples_per_s"], lambda v: v >= 5e6),
        "phantom generate + cold compile on first load <= 40 s there": met(
            gc, lambda v: v * SLOWER_MACHINE_FACTOR <= 40),
        "generated/phantom_omni <= 5 MB": met(r["phantom_folder_bytes"], lambda v: v <= 5e6),
        "control_step_lyapunov <= 1200 SX instructions": met(
            r["control_step_lyapunov_instructions"], lambda v: v <= 1200),
    }
    sc = r.get("scaling")
    if sc:
        six = next((row for row in sc["rows"] if row["model"] == "planar_arm_6"), None)
        goals["planar_arm_6 folder <= 10 MB"] = met(six and six["generated_bytes"],
                                                    lambda v: v <= 10e6)
        goals["planar_arm_6 generated in <= 40 s there"] = met(
            six and six["generate_seconds"], lambda v: v * SLOWER_MACHINE_FACTOR <= 40)
        for key in ("generated_bytes", "control_step_fixed_instructions"):
            goals[f"{key} grows as n^2.3 or slower"] = met(sc["exponents"].get(key),
                                                          lambda v: v <= 2.3)
        panda = next((row for row in sc["rows"] if row["model"] == "panda"), None)
        if panda is not None:
            f = SLOWER_MACHINE_FACTOR
            goals["panda generate <= 120 s there"] = met(panda["generate_seconds"],
                                                          lambda v: v * f <= 120)
            goals["panda folder <= 20 MB"] = met(panda["generated_bytes"], lambda v: v <= 20e6)
            goals["panda control_step_fixed <= 60 us there"] = met(
                panda["control_step_fixed_ns"], lambda v: v * f <= 60e3)
            goals["panda closed loop >= 1e4 samples/s per core there"] = met(
                panda["closed_loop_samples_per_s"], lambda v: v / f >= 1e4)
            goals["panda did not diverge (fixed law)"] = not panda["diverged"]
        for row in sc["rows"]:
            if row.get("psi_to_aba_python") is None:
                continue
            for figure, bound in PINOCCHIO_RATIO_GOALS.items():
                goals[f"{row['model']} {figure} <= {bound}"] = met(
                    row[figure], lambda v, bound=bound: v <= bound)
            goals[f"{row['model']} psi batch >= 1e6 states/s"] = met(
                row["psi_batch_states_per_s"], lambda v: v >= 1e6)
            if row.get("batch_threads", 1) >= 2:
                goals[f"{row['model']} psi batch on {row['batch_threads']} cores >= 1.8e6 "
                      "states/s"] = met(row["psi_batch_all_cores_states_per_s"],
                                        lambda v: v >= 1.8e6)
            goals[f"{row['model']} psi batch >= 10x a python loop over aba"] = met(
                row["psi_batch_to_aba_python_loop"], lambda v: v >= 10)
        b = sc["baseline"]
        goals["control step not slower than the flat form"] = met(
            b["control_step_ratio_structured_to_flat"], lambda v: v <= 1.0)
        goals["closed loop not slower than the flat form"] = met(
            b["closed_loop_ratio_structured_to_flat"], lambda v: v >= 1.0)
    return goals


def format_bench(result: dict) -> str:
    """The terminal text of ``itogen bench``."""
    lines = []
    for key, value in result.items():
        if key == "scaling":
            from itogen.runtime.bench.scaling import format_scaling

            lines.append(format_scaling(value))
        elif key not in ("machine", "goals"):
            lines.append(f"{key:40s} {value:.4g}" if isinstance(value, float)
                         else f"{key:40s} {value}")
    for goal, met in result["goals"].items():
        state = "met" if met else "MISSED" if met is False else "not measured"
        lines.append(f"goal {goal:35s} {state}")
    return "\n".join(lines)
