"""The bench's scaling section: exponents, the goals read from its rows, the log–log plot."""

from __future__ import annotations

import numpy as np

from itogen.runtime.bench import scaling as bench_scaling


def test_exponents_recover_known_powers():
    rows = [{"n": n, **{key: 3.0 * n ** 2.5 for key in bench_scaling.FIGURES}}
            for n in (2, 3, 4, 5)]
    rows[0]["closed_loop_samples_per_s"] = 0.0          # not positive: left out
    got = bench_scaling.exponents(rows)
    assert "closed_loop_samples_per_s" not in got
    assert all(abs(v - 2.5) < 1e-12 for v in got.values())


def test_plot_has_every_figure(tmp_path):
    rows = [{"model": f"planar_arm_{n}", "n": n,
             **{key: float(n ** 2 + k) for k, key in enumerate(bench_scaling.FIGURES)}}
            for n in (2, 3, 4)]
    result = {"rows": rows, "exponents": bench_scaling.exponents(rows)}
    path = bench_scaling.plot_scaling(result, tmp_path / "figs" / "scaling.png")
    assert path.is_file() and path.stat().st_size > 10_000
    assert np.isfinite(list(result["exponents"].values())).all()


def test_terminal_table_shows_every_header_whole():
    """The headers were cut at 12 characters ("compile_seco", "closed_loop_"); each is now as
    in report.md, whole, and every row and the exponents line up under them."""
    rows = [{"model": name, "n": n, **{key: float(10 ** k * n) for k, key in
                                       enumerate(bench_scaling.FIGURES)}}
            for name, n in (("planar_arm_2", 2), ("a_long_urdf_robot_name", 7))]
    sc = {"rows": rows, "exponents": bench_scaling.exponents(rows)}
    lines = bench_scaling.format_scaling(sc).splitlines()
    head = lines[1]
    for _, label in bench_scaling.SCALING_COLUMNS:
        assert label in head, (label, head)
    assert "a_long_urdf_robot_name" in lines[3]
    assert len({len(line) for line in lines[1:]}) == 1, lines    # aligned columns
    ends = [head.index(f" {label}") + 1 + len(label) for _, label in
            bench_scaling.SCALING_COLUMNS]
    for line in lines[2:4]:
        assert all(line[e - 1] != " " for e in ends), (line, head)   # right-aligned under each


def test_python_call_goals_are_read_from_each_urdf_row():
    """Each URDF row's calls beside Pinocchio become goals (each ratio at its own bound, the
    batch's states per second on one core and on all, its ratio to a Python loop over aba); a
    row Pinocchio did not time gives none."""
    from itogen.runtime.bench.run import PINOCCHIO_RATIO_GOALS, _goals

    row = {"model": "ur5", "psi_to_aba_python": 0.39, "M_to_crba_python": 0.61,
           "psi_jac_to_aba_derivatives_python": 0.9, "regressor_to_pin_regressor_python": 0.8,
           "psi_batch_states_per_s": 1.2e6, "batch_threads": 2,
           "psi_batch_all_cores_states_per_s": 1.7e6, "psi_batch_to_aba_python_loop": 4.0}
    untimed = {"model": "planar_arm_2", "psi_to_aba_python": None}
    r = dict.fromkeys(["generate_seconds", "compile_seconds", "control_step_ns",
                       "closed_loop_samples_per_s", "mle_samples_per_s", "phantom_folder_bytes",
                       "control_step_lyapunov_instructions"])
    r["scaling"] = {"rows": [untimed, row], "exponents": {},
                    "baseline": {"control_step_ratio_structured_to_flat": None,
                                 "closed_loop_ratio_structured_to_flat": None}}
    goals = _goals(r)
    assert PINOCCHIO_RATIO_GOALS["psi_to_aba_python"] == 0.4
    assert goals["ur5 psi_to_aba_python <= 0.4"] is True
    assert goals["ur5 M_to_crba_python <= 0.6"] is False
    assert goals["ur5 psi_jac_to_aba_derivatives_python <= 0.5"] is False
    assert goals["ur5 regressor_to_pin_regressor_python <= 1.0"] is True
    assert goals["ur5 psi batch >= 1e6 states/s"] is True
    assert goals["ur5 psi batch on 2 cores >= 1.8e6 states/s"] is False
    assert goals["ur5 psi batch >= 10x a python loop over aba"] is False
    assert not any(k.startswith("planar_arm_2 psi") for k in goals)
