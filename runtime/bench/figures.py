"""What ``itogen bench --json`` holds: every figure by key, what it measures [unit], and
when it may be missing or null.

Besides these, the JSON has ``quick`` (bool), ``machine`` (strings and the core count: where
the times were taken) and ``goals`` (each goal met, missed, or null when this run did not
measure its figure). Every figure is a finite number except where :data:`NEEDS` names what
this machine lacks.
"""

from __future__ import annotations

#: The top-level figures. The Phantom's ``control_step_lyapunov`` is "the step".
TOP = {
    "control_step_ns": "the step in the hand-written C loop (-O2) [ns]",
    "control_step_steps": "steps that loop was timed over [1]",
    "python_vm_call_us": "the step as a CasADi Function called from Python [µs]",
    "numpy_step_us": "the plain-numpy reference step (runtime.control.reference_numpy) [µs]",
    "closed_loop_samples_per_s": "the generated closed loop (Test A), one core [samples/s]",
    "closed_loop_samples_per_s_parallel": "the same, one thread per core [samples/s]",
    "python_loop_samples_per_s": "the compiled step and a numpy plant in a Python loop "
                                 "[samples/s]",
    "closed_loop_vs_python_loop": "closed_loop_samples_per_s / python_loop_samples_per_s [1]",
    "mle_samples": "samples of the Chapter 6 record estimated from [1]",
    "mle_samples_per_s": "the `ls` estimator on that record [samples/s]",
    "nlp_seconds": "IPOPT on the same record [s]",
    "generate_seconds": "generating every function of the Phantom [s]",
    "compile_seconds": "its first load, compiling the eager groups into an empty cache [s]",
    "lazy_compile_seconds": "then compiling its lazily compiled groups [s]",
    "phantom_folder_bytes": "the committed generated/phantom_omni [bytes]",
    "control_step_lyapunov_instructions": "the step's flat SX instructions [1]",
}
#: Top-level figures a ``--quick`` run leaves out (the Phantom's generate and cold compile:
#: 66 s here in the full run).
FULL_ONLY = ("generate_seconds", "compile_seconds", "lazy_compile_seconds")

#: The figures of each row of ``scaling.rows`` (beside ``model``, ``n`` and ``diverged``).
ROW = {
    "psi_instructions": "psi's flat SX instructions [1]",
    "psi_jac_instructions": "psi_jac's [1]",
    "M_instructions": "M's [1]",
    "control_step_fixed_instructions": "control_step_fixed's [1]",
    "control_step_fixed_instructions_structured": "control_step_fixed's own code, its kernels "
                                                  "called [1]",
    "force_observer_step_instructions": "force_observer_step's [1]",
    "generated_bytes": "the generated folder [bytes]",
    "c_bytes": "its .c and .h files [bytes]",
    "serialized_bytes": "its serialized Functions [bytes]",
    "generate_seconds": "generating the folder [s]",
    "compile_seconds": "its first load, compiling into an empty cache [s]",
    "control_step_fixed_ns": "control_step_fixed in the hand-written C loop (-O2) [ns]",
    "closed_loop_samples_per_s": "the fixed law's generated closed loop, one core [samples/s]",
}
#: The figures of a URDF robot's row only (a full run, from a source checkout's URDFs).
URDF_ROW = {
    "psi_c_ns": "psi in a C loop (-O2) [ns]",
    "psi_machine_instructions": "one call of psi (valgrind) [1]",
    "force_observer_step_ns": "force_observer_step in a C loop (-O2) [ns]",
    "force_stream_ns": "the force observer's online sample (the step and a 20-sample lag, "
                       "runtime/c/force_stream.c) in a C loop, as c-example --force builds "
                       "it (-O3 -march=native) [ns]",
    "force_stream_machine_instructions": "one such sample (valgrind; built for x86-64-v3, "
                                         "AVX2 and FMA, on x86-64) [1]",
    "force_stream_imm_ns": "the same with two modes (--imm levels: runtime/c/force_imm.c over "
                           "the step's update and prediction generated apart) [ns]",
    "force_stream_imm_machine_instructions": "one such sample (valgrind) [1]",
    "force_observer_python_khz": "itogen.force_observer's step from Python, lag 20 [kHz]",
    "force_observer_python_engine": "its engine (c: the stream above, in one call) [-]",
    "force_observer_imm_python_khz": "the same of two modes (over the step's halves) [kHz]",
    "psi_ctypes_python_us": "psi from Python through ctypes [µs]",
    "psi_python_us": "psi from Python (the call extension) [µs]",
    "M_python_us": "M from Python [µs]",
    "psi_jac_python_us": "psi_jac from Python [µs]",
    "aba_python_us": "Pinocchio's aba from Python [µs]",
    "crba_python_us": "Pinocchio's crba from Python [µs]",
    "computeABADerivatives_python_us": "Pinocchio's computeABADerivatives from Python [µs]",
    "psi_to_aba_python": "psi_python_us / aba_python_us [1]",
    "M_to_crba_python": "M_python_us / crba_python_us [1]",
    "psi_jac_to_aba_derivatives_python": "psi_jac_python_us / "
                                         "computeABADerivatives_python_us [1]",
    "full_regressor_python_us": "the joint-torque regressor [Y | Y_f] from Python [µs]",
    "computeJointTorqueRegressor_python_us": "Pinocchio's computeJointTorqueRegressor from "
                                             "Python [µs]",
    "regressor_to_pin_regressor_python": "full_regressor_python_us / "
                                         "computeJointTorqueRegressor_python_us [1]",
    "psi_batch_states_per_s": "psi.batch over 10⁵ states [states/s]",
    "batch_threads": "the threads of gen.batch: the cores this process may use, at most 4",
    "psi_batch_all_cores_states_per_s": "gen.batch('psi', …) over 10⁵ states on batch_threads "
                                        "threads [states/s]",
    "psi_batch_all_cores_to_one": "psi_batch_all_cores_states_per_s / psi_batch_states_per_s",
    "psi_batch_to_aba_python_loop": "psi_batch_states_per_s × aba_python_us / 10⁶: the batch "
                                    "against a Python loop over aba [1]",
}
#: The exponents in n fitted over the planar arms (``scaling.exponents``), by row figure.
EXPONENTS = ("psi_instructions", "psi_jac_instructions", "control_step_fixed_instructions",
             "force_observer_step_instructions", "generated_bytes", "generate_seconds",
             "compile_seconds", "control_step_fixed_ns", "closed_loop_samples_per_s")

#: The flat baseline (``scaling.baseline``): the step and its closed loop with every kernel
#: inlined (before the restructuring) against the generated (structured) form.
BASELINE = {
    "flat_instructions": "the flat step's SX instructions [1]",
    "structured_flat_instructions": "the generated step's, every kernel inlined [1]",
    "flat_c_bytes": "the flat control_lyapunov.c [bytes]",
    "structured_c_bytes": "the generated control_lyapunov.c, without the kernels.c it links "
                          "[bytes]",
    "structured_kernels_c_bytes": "the generated kernels.c, every group's kernels [bytes]",
    "flat_control_step_ns": "the flat step in the hand-written C loop [ns]",
    "structured_control_step_ns": "the generated step in the same loop [ns]",
    "flat_closed_loop_samples_per_s": "the flat closed loop, one core [samples/s]",
    "structured_closed_loop_samples_per_s": "the generated closed loop [samples/s]",
    "flat_control_step_machine_instructions": "one flat step (valgrind) [1]",
    "structured_control_step_machine_instructions": "one generated step (valgrind) [1]",
    "flat_closed_loop_machine_instructions_per_sample": "the flat loop per sample "
                                                        "(valgrind) [1]",
    "structured_closed_loop_machine_instructions_per_sample": "the generated loop's [1]",
    "control_step_ratio_structured_to_flat": "structured / flat ns per step [1]",
    "closed_loop_ratio_structured_to_flat": "structured / flat samples per second [1]",
}

#: Figures that are null where this machine lacks a tool: key → the tool (its executable or
#: Python module).
NEEDS = {
    "psi_machine_instructions": "valgrind",
    "flat_control_step_machine_instructions": "valgrind",
    "structured_control_step_machine_instructions": "valgrind",
    "flat_closed_loop_machine_instructions_per_sample": "valgrind",
    "structured_closed_loop_machine_instructions_per_sample": "valgrind",
    "aba_python_us": "pinocchio",
    "crba_python_us": "pinocchio",
    "computeABADerivatives_python_us": "pinocchio",
    "psi_to_aba_python": "pinocchio",
    "M_to_crba_python": "pinocchio",
    "psi_jac_to_aba_derivatives_python": "pinocchio",
    "psi_batch_to_aba_python_loop": "pinocchio",
    "computeJointTorqueRegressor_python_us": "pinocchio",
    "regressor_to_pin_regressor_python": "pinocchio",
}
