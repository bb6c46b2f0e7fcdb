"""The ``itogen`` command: parse arguments, call library functions, print.

Every failure caused by user input prints one line on stderr and exits 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from runtime.core.campaign_args import add_campaign_args, campaign_given, campaign_options
from runtime.core.errors import ItogenError

DESCRIPTION = """\
itogen — CasADi symbolic model-to-code toolchain for stochastic robot control and estimation.
A robot is written once as kinetic and potential energy; itogen derives M(q) and N(q, qdot),
generates C and serialized CasADi Functions, and checks them against the thesis."""


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line (exit 2), not a usage dump."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def _add_model_args(p, *, required: bool):
    g = p.add_mutually_exclusive_group(required=required)
    g.add_argument("--model", metavar="NAME",
                   help="built-in model: phantom_omni, phantom_omni_printed, planar_arm_2, "
                        "planar_arm_3")
    g.add_argument("--model-file", metavar="PATH",
                   help="a Python file defining build() -> symbolic.lagrangian.RobotModel")
    g.add_argument("--urdf", metavar="PATH",
                   help="a fixed-base robot's URDF (revolute, continuous, prismatic and fixed "
                        "joints; meshes are not read)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="itogen", description=DESCRIPTION,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)

    p = sub.add_parser("derive", help="print the derived M(q) and N(q, qdot)",
                       description="Print M(q) and N(q, qdot) from the sympy derivation.")
    _add_model_args(p, required=True)
    p.add_argument("--latex", action="store_true", help="print LaTeX instead of pretty text")

    p = sub.add_parser(
        "generate", help="write generated/<model>/ (C, .casadi, manifest.json)",
        description="Generate C sources, serialized Functions and manifest.json for a model "
                    "(default: every committed built-in model).")
    _add_model_args(p, required=False)
    p.add_argument("--out", metavar="DIR", default="generated",
                   help="output root; the model goes to DIR/<model>/ (default: ./generated)")
    p.add_argument("--check", action="store_true",
                   help="regenerate into a temporary folder and exit 1 if DIR differs")

    p = sub.add_parser("check", help="run the machine-checkable claims; exit 1 if any fails",
                       description="Run every check (thesis equations, sympy, closed forms, "
                                   "finite differences, generated-code equivalence).")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--quick", action="store_true",
                   help="leave out the Monte Carlo checks (about a minute of the run)")
    p.add_argument("--urdf", metavar="PATH",
                   help="check a URDF robot's model instead: against Pinocchio (if installed), "
                        "psi_jac by central differences, the sympy twin (n ≤ 3)")

    p = sub.add_parser(
        "simulate", help="closed-loop Monte Carlo through the generated control loop",
        description="Simulate a scenario (plant, EKF, gain law, computed torque) over seeds "
                    "0..N-1 and print per-joint RMS errors.")
    p.add_argument("--scenario", metavar="test-a|test-b|FILE.toml",
                   help="required unless --urdf is given (then: the documented default — a "
                        "0.5 Hz reference around the middle of the joint limits, Test A's noise "
                        "and gains, τ_max from the URDF's effort limits)")
    p.add_argument("--urdf", metavar="PATH",
                   help="a robot's URDF; its code is generated on first use into the cache")
    p.add_argument("--law", default="lyapunov", choices=("thesis", "lyapunov", "fixed",
                                                         "workbook"))
    p.add_argument("--observer", choices=("cd-ekf", "kalman-bucy"),
                   help="override the scenario's observer (workbook uses its low-pass filter)")
    p.add_argument("--seeds", type=int, default=5, metavar="N", help="(default: 5)")
    p.add_argument("--out", metavar="DIR", help="also write figures and summary.json to DIR")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_campaign_args(p)

    p = sub.add_parser(
        "c-example", help="write a self-contained C program running a generated control step",
        description="Write DIR with the generated sources of one law, a hand-written C loop, "
                    "a Makefile (-std=c99 -Wall -Wextra -Werror -O2), the inputs of a simulated "
                    "run and the outputs Python computed for them.")
    p.add_argument("--law", default="lyapunov", choices=("thesis", "lyapunov", "fixed",
                                                         "workbook"))
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--scenario", metavar="test-a|test-b|FILE.toml",
                   help="(default: test-a, or the URDF's default scenario with --urdf)")
    p.add_argument("--urdf", metavar="PATH",
                   help="a robot's URDF; its code is generated on first use into the cache")
    p.add_argument("--samples", type=int, default=2000, metavar="N", help="(default: 2000)")

    p = sub.add_parser(
        "estimate", help="estimate a slave robot's PD gains and the environment force (Ch. 6)",
        description="Maximum-likelihood estimate of the slave's Kp, Kd (and σ_E) with "
                    "Cramér–Rao bounds, from a simulated record (--scenario) or from your own "
                    "recorded data (--data FILE.csv|.npz with columns t,qm_1..qm_n,qs_1..qs_n,"
                    "tau_1..tau_n; tau = master torque).")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scenario", metavar="ch6|FILE.toml",
                     help="simulate a record (default with --urdf: a default master–slave "
                          "scenario for that robot, Kp = 100 I, Kd = 14 I in acceleration units)")
    src.add_argument("--data", metavar="FILE")
    p.add_argument("--urdf", metavar="PATH",
                   help="a robot's URDF as the model (its code generated once into the cache)")
    p.add_argument("--model", metavar="NAME", help="generated model (default: the scenario's, "
                                                     "or phantom_omni for --data)")
    p.add_argument("--samples", type=int, metavar="N", help="record length (scenario)")
    p.add_argument("--method", default="ls", choices=("ls", "linearized", "nlp"))
    p.add_argument("--sigma-e", type=float, metavar="S",
                   help="known σ_E [N·m·s^½]; estimated jointly when omitted")
    p.add_argument("--structure", default="full", choices=("full", "diagonal"),
                   help="diagonal: off-diagonal gains fixed at 0 (with --method nlp)")
    p.add_argument("--trials", type=int, default=0, metavar="M",
                   help="Monte Carlo over M independent simulated records")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", metavar="DIR", help="write figures and force_estimate.csv")
    p.add_argument("--json", action="store_true")
    add_campaign_args(p)

    p = sub.add_parser("simulate-slave", help="write a simulated master–slave record (CSV/NPZ)",
                       description="Simulate the master–slave system and write the record "
                                   "that `itogen estimate --data` reads.")
    p.add_argument("--scenario", default="ch6", metavar="ch6|FILE.toml")
    p.add_argument("--samples", type=int, metavar="N")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, metavar="FILE.csv")

    p = sub.add_parser(
        "sensitivity", help="mean-square error, its terms, bounds and worst case (Ch. 5)",
        description="Predicted E‖ξ‖² of the closed loop from its exact linearisation (gains "
                    "+10 %%, θ at the upper corner of Table 4.2's box), the split X1…X4 of "
                    "(5.23), the bounds (5.24–5.28), an AD gradient check, Monte Carlo, the "
                    "printed A_t (5.9) against the exact one, and the worst θ in the box.")
    p.add_argument("--scenario", default="test-a", metavar="test-a|test-b|FILE.toml")
    p.add_argument("--law", default="fixed", choices=("fixed", "lyapunov"))
    p.add_argument("--trials", type=int, default=20, metavar="M",
                   help="Monte Carlo runs (default: 20)")
    p.add_argument("--out", metavar="DIR", help="write the figure and sensitivity.json")
    p.add_argument("--json", action="store_true")
    add_campaign_args(p)

    p = sub.add_parser(
        "bench", help="benchmark the generated code against its baselines",
        description="Median of repeated runs for each figure, beside its baseline measured in "
                    "the same run: the C control step, the closed loop, the MLE on a 10⁶-sample "
                    "record, generation and compilation; then the scaling section — planar arms "
                    "n = 2…7 and the UR5 and Panda URDFs of a source checkout, each generated, "
                    "compiled cold and timed, exponents in n, Panda's psi beside Pinocchio's "
                    "aba, and the flat (all-inlined) form of the Phantom's loop as baseline. "
                    "Instruction counts (SX and valgrind) are machine-independent; times are "
                    "this machine's.")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quick", action="store_true",
                   help="fewer and shorter runs; scaling over planar arms n = 2…4 only")
    p.add_argument("--no-scaling", action="store_true",
                   help="leave out the scaling section (planar arms n = 2…7: generate, "
                        "compile and time each; a few minutes)")
    p.add_argument("--out", metavar="DIR",
                   help="also write DIR/bench.json and DIR/scaling.png (the log–log plot)")

    p = sub.add_parser("reproduce", help="run the experiments and write report.md",
                       description="Run everything implemented and write OUT/report.md.")
    p.add_argument("--out", metavar="DIR", default="results", help="(default: ./results)")
    p.add_argument("--quick", action="store_true", help="shorter runs (under a minute)")
    return parser


def _model(args):
    from symbolic.models import from_urdf, load_model, load_model_file

    if getattr(args, "urdf", None):
        model = from_urdf(args.urdf)
        for note in model.manifest_extra.get("notes", []):
            print(f"itogen: note: {note}", file=sys.stderr)
        return model
    return load_model_file(args.model_file) if args.model_file else load_model(args.model)


def cmd_derive(args) -> int:
    import sympy as sp

    model = _model(args)
    d = model.sympy_simplified
    print(f"# {model.name}" + (f": {model.description}" if model.description.strip() else ""))
    for label, expr in (("M(q)", d.M), ("N(q, qdot)", d.N)):
        print(f"{label} =")
        print(d.latex(expr) if args.latex else sp.pretty(expr, use_unicode=True, wrap_line=False))
        print()
    return 0


def cmd_generate(args) -> int:
    from symbolic.codegen import check_model, generate_model
    from symbolic.models.registry import COMMITTED_MODELS, load_model

    given = args.model or args.model_file or args.urdf
    models = [_model(args)] if given else [load_model(name) for name in COMMITTED_MODELS]
    if not args.check:
        for model in models:
            print(f"wrote {generate_model(model, args.out)}")
        return 0
    results = [check_model(model, args.out) for model in models]
    for r in results:
        print(r.summary())
    if all(r.ok for r in results):
        return 0
    fix = "itogen generate" + ("" if args.out == "generated" else f" --out {args.out}")
    if given:
        fix += (f" --model {args.model}" if args.model else f" --model-file {args.model_file}"
                if args.model_file else f" --urdf {args.urdf}")
    print(f"generated code is out of date; run `{fix}` and commit the result", file=sys.stderr)
    return 1


def cmd_check(args) -> int:
    from runtime.checks import run_checks

    checks = run_checks(None if args.json else print, quick=args.quick, urdf=args.urdf)
    if args.json:
        print(json.dumps({"checks": [c.as_dict() for c in checks]}, indent=2, ensure_ascii=False))
    else:
        failed = [c.name for c in checks if not c.passed]
        print(f"{len(checks) - len(failed)} of {len(checks)} checks pass"
              + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 0 if all(c.passed for c in checks) else 1


def cmd_simulate(args) -> int:
    from runtime.control.simulate import simulate
    from runtime.core.urdf import scenario_and_model

    scenario, model = scenario_and_model(args.scenario, args.urdf)
    summary = simulate(scenario, args.law, seeds=args.seeds, observer=args.observer,
                       model=model, keep_runs=bool(args.out), **campaign_options(args))
    runs = summary.pop("_runs", None)
    if args.out:
        from runtime.control.plots import plot_run

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        for path in plot_run(runs[0], out, f"{scenario.name}_{args.law}",
                             " (simulation, seed 0)", law=args.law):
            print(f"wrote {path}", file=sys.stderr)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        from runtime.control.simulate import format_summary

        print(format_summary(summary))
    return 0


def cmd_c_example(args) -> int:
    from runtime.control.c_example import write_c_example
    from runtime.core.urdf import scenario_and_model

    if args.urdf is None and args.scenario is None:
        args.scenario = "test-a"
    scenario, model = scenario_and_model(args.scenario, args.urdf)
    out = write_c_example(args.out, law=args.law, scenario=scenario, model=model,
                          samples=args.samples)
    print(f"wrote {out}; build and run with `make -C {out} run` or "
          f"`cmake -S {out} -B {out}/build && cmake --build {out}/build --target run`")
    return 0


def cmd_estimate(args) -> int:
    from runtime.estimation.run import format_estimate, run_estimate

    if args.data and args.trials:
        raise ItogenError("--trials needs --scenario (Monte Carlo simulates new records)")
    if args.trials == 1 or args.trials < 0:
        raise ItogenError("--trials must be 0 or at least 2")
    campaign = campaign_options(args)
    if not args.trials and campaign_given(args):
        raise ItogenError("--executor, --scheduler, --workers, --checkpoint and --resume "
                          "apply to --trials M")
    scenario, model = args.scenario, args.model
    if args.urdf:
        from runtime.core.loader import read_manifest
        from runtime.core.scenario import default_ch6_scenario, load_scenario
        from runtime.core.urdf import generated_for_urdf

        model = str(generated_for_urdf(args.urdf))
        if scenario is not None:
            scenario = load_scenario(scenario, kind="ch6", model=model)
        elif args.data is None:
            scenario = default_ch6_scenario(read_manifest(Path(model)), model)
    elif args.scenario is None and args.data is None:
        raise ItogenError("give --scenario (ch6 or a .toml file), --data FILE or --urdf PATH")
    result = run_estimate(scenario=scenario, data=args.data, model=model,
                          samples=args.samples, method=args.method, sigma_e=args.sigma_e,
                          structure=args.structure, trials=args.trials, out=args.out,
                          seed=args.seed, campaign=campaign)
    print(json.dumps(result, indent=2) if args.json else format_estimate(result))
    return 0


def cmd_simulate_slave(args) -> int:
    from runtime.estimation.run import run_simulate_slave

    print(f"wrote {run_simulate_slave(args.scenario, args.samples, args.out, args.seed)}")
    return 0


def cmd_sensitivity(args) -> int:
    from runtime.sensitivity.run import format_sensitivity, run_sensitivity

    if args.trials < 2:
        raise ItogenError("--trials must be at least 2")
    options = campaign_options(args)
    if options.get("checkpoint"):
        raise ItogenError("--checkpoint is for one campaign; sensitivity runs two (perturbed "
                          "case and worst case)")
    result = run_sensitivity(args.scenario, law=args.law, trials=args.trials, out=args.out,
                             campaign=options)
    if args.out:
        Path(args.out, "sensitivity.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2) if args.json else format_sensitivity(result))
    return 0


def cmd_bench(args) -> int:
    from runtime.bench.run import format_bench, run_bench

    result = run_bench(quick=args.quick, scaling=not args.no_scaling)
    if args.out:
        from runtime.bench.scaling import plot_scaling

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "bench.json").write_text(json.dumps(result, indent=2) + "\n")
        if "scaling" in result:
            plot_scaling(result["scaling"], out / "scaling.png")
    print(json.dumps(result, indent=2) if args.json else format_bench(result))
    return 0


def cmd_reproduce(args) -> int:
    from runtime.report.reproduce import reproduce

    path = reproduce(Path(args.out), quick=args.quick)
    print(f"wrote {path}")
    return 0


COMMANDS = {"derive": cmd_derive, "generate": cmd_generate, "check": cmd_check,
            "simulate": cmd_simulate, "c-example": cmd_c_example, "estimate": cmd_estimate,
            "simulate-slave": cmd_simulate_slave, "sensitivity": cmd_sensitivity,
            "bench": cmd_bench, "reproduce": cmd_reproduce}


def _message(exc: Exception) -> str:
    """The error's line; an OS error as 'PATH: what is wrong' instead of '[Errno N] ...'."""
    if not (isinstance(exc, OSError) and exc.filename and exc.strerror):
        return str(exc)
    if isinstance(exc, NotADirectoryError | FileExistsError) and not Path(exc.filename).is_dir():
        return f"{exc.filename}: a file is in the way of this folder (it or a parent is a file)"
    return f"{exc.filename}: {exc.strerror.lower()}"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except BrokenPipeError:  # output piped into `head`: not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:
        # ItogenError, symbolic's ModelError (which marks itself, since symbolic must not
        # import runtime) and file-system errors are the user's to fix: one line, exit 2.
        if not (isinstance(exc, ItogenError | OSError) or getattr(exc, "user_error", False)):
            raise
        print(f"itogen: error: {_message(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("itogen: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
