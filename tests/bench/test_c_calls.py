"""The C the bench times and counts: the c-example program's ``--bench`` mode and
``call_count.c`` under valgrind, built from sources or from objects compiled once."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from itogen.runtime.bench import c_calls
from itogen.runtime.control.c_example import write_c_example
from itogen.runtime.core.loader import read_manifest
from itogen.runtime.core.scenario import default_scenario

GENERATED = Path(__file__).resolve().parents[2] / "generated"

pytestmark = pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None,
                                reason="needs cc and make")


def test_bench_mode_reads_params_once(tmp_path):
    """``control_loop --bench`` restarts its replay from the initial observer state it keeps
    in memory: params.txt is opened once, so a FIFO written once feeds 40 steps over a replay
    of 5 samples (8 restarts). Re-reading the file at each restart, inside the timed loop,
    cost ~1 µs a step at 200 samples, more than the Phantom's step itself; a program that
    opens the FIFO again waits for a writer that never comes, and the run times out."""
    folder = GENERATED / "planar_arm_2"
    scenario = default_scenario(read_manifest(folder), str(folder))
    example = write_c_example(tmp_path / "example", law="fixed", scenario=scenario, samples=5)
    subprocess.run(["make", "-s", "-C", str(example)], check=True, capture_output=True)
    fifo = tmp_path / "params.fifo"
    os.mkfifo(fifo)
    proc = subprocess.Popen([str(example / "control_loop"), "--bench", "40", str(fifo),
                             str(example / "inputs.txt")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        _write_once(fifo, (example / "params.txt").read_text(), proc)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0 and '"steps": 40' in out, err


def _write_once(fifo: Path, text: str, reader: subprocess.Popen) -> None:
    """Write ``text`` into ``fifo`` once ``reader`` has opened it (or fail if it exits or
    takes a minute first), then close it."""
    deadline = time.monotonic() + 60
    while True:
        try:
            fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)     # ENXIO: no reader yet
            break
        except OSError:
            assert reader.poll() is None, reader.communicate()
            assert time.monotonic() < deadline, "the program never opened params"
            time.sleep(0.05)
    os.set_blocking(fd, True)
    with os.fdopen(fd, "w") as writer:
        writer.write(text)


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="no valgrind")
def test_instruction_count_is_repeatable_and_grows_with_the_work(tmp_path):
    """Counts are machine instructions of one call: the same twice, the same from objects
    compiled once as from one build of the sources, and the closed loop's 1000-sample chunk
    costs more than a thousand control steps of the same law."""
    folder = GENERATED / "phantom_omni"
    objects = c_calls.compile_objects(folder, ("control_fixed",), tmp_path)["control_fixed"]
    assert sorted(Path(o).name for o in objects) == ["control_fixed.o", "kernels.o"]
    step = c_calls.instructions_per_call(folder, "control_fixed", "control_step_fixed",
                                         objects=objects)
    again = c_calls.instructions_per_call(folder, "control_fixed", "control_step_fixed")
    chunk = c_calls.instructions_per_call(folder, "control_fixed", "closed_loop_sim_fixed",
                                          objects=objects)
    assert step is not None and step == again and step > 100
    assert chunk > 1000 * step
