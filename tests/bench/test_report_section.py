"""The report's Performance section speaks to a user: each figure beside its anchor (the 1 kHz
period, a Python loop, Pinocchio) and what it means, and the targets as a count, not an
internal list of "goals of the performance issues"."""

from __future__ import annotations

import json

from itogen.runtime.bench.report import section_performance
from itogen.runtime.report.context import ReportContext
from itogen.runtime.report.document import Report

RESULT = {"control_step_ns": 2500.0, "python_vm_call_us": 40.0, "numpy_step_us": 300.0,
          "closed_loop_samples_per_s": 5e5, "python_loop_samples_per_s": 2e4,
          "closed_loop_vs_python_loop": 25.0, "closed_loop_samples_per_s_parallel": 9e5,
          "mle_samples": 10**6, "mle_samples_per_s": 4e6, "nlp_seconds": 0.4,
          "goals": {"control_step_ns <= 200": False, "mle >= 5e6 samples/s": False,
                    "generated/phantom_omni <= 5 MB": True},
          "machine": {"cpu": "a test CPU", "cores": 2, "compiler": "cc", "casadi": "3.8.2"},
          "scaling": None}


def test_each_figure_says_what_it_means_beside_its_anchor(tmp_path):
    (tmp_path / "bench.json").write_text(json.dumps(RESULT))
    report = Report("test")
    section_performance(report, ReportContext(quick=True, out=tmp_path, progress=False))
    (heading, body), = report.sections
    assert heading == "Performance"
    assert "| one control step (EKF, gain, computed torque) in C | 2.5e+03 ns | 0.25 % of a " \
           "1 kHz loop's 1 ms period |" in body
    text = " ".join(body.split())
    assert "a 10 s run at 1 kHz in 20 ms" in text and "(25× slower)" in text
    assert "a 20 s record estimated in 5 ms" in text
    assert "1 of 3 are met here; not met: control_step_ns <= 200, mle >= 5e6 samples/s" in text
    assert "Goals of the performance issues" not in body
