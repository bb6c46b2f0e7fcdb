"""The ``itogen`` command: parse arguments, call library functions, print.

Every failure caused by user input prints one line on stderr and exits 2.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from itogen.runtime.arguments import build_parser, flag, urdf_options
from itogen.runtime.core.campaign_args import campaign_given, campaign_options
from itogen.runtime.core.errors import ItogenError


def _model(args):
    from itogen.symbolic.dynamics.models import from_urdf, load_model, load_model_file

    options = urdf_options(args)
    if getattr(args, "urdf", None):
        model = from_urdf(args.urdf, **options)
        for note in model.manifest_extra.get("notes", []):
            print(f"itogen: note: {note}", file=sys.stderr)
        return model
    return load_model_file(args.model_file) if args.model_file else load_model(args.model)


def _workspace(args):
    """The model of ``--model``/``--model-file``/``--urdf`` with what to generate for it."""
    from itogen.symbolic.codegen.committed import generate_options
    from itogen.symbolic.codegen.workspace import Workspace

    options = generate_options(args.model) if getattr(args, "model", None) else None
    return Workspace(_model(args), options) if options else Workspace(_model(args))


#: Joints up to which ``derive --urdf`` prints M and N symbolically without being asked: a
#: 3-joint URDF takes 20–40 s (chain_prismatic, finger_edu), a 6-joint one minutes.
DERIVE_JOINTS = 3


def cmd_derive(args) -> int:
    import sympy as sp

    from itogen.runtime.core.progress import Progress
    from itogen.symbolic.dynamics.printing import DIGITS, DROP, estimated_seconds, printable

    model = _model(args)
    numeric = bool(args.urdf)          # a URDF's θ are its inertial values: print at them
    if numeric and model.n > DERIVE_JOINTS and not args.symbolic:
        print(_numeric_summary(model))
        print(f"itogen: note: {model.n} joints: the symbolic M and N would take roughly "
              f"{_duration(estimated_seconds(model.n))} (extrapolated from 3 s at 2 joints and "
              f"30 s at 3 on a 2-core machine; derive prints them for up to {DERIVE_JOINTS} "
              "joints); this is M and N at one state. Pass --symbolic to wait for them",
              file=sys.stderr)
        return 0
    with Progress(1, f"deriving {model.name} (sympy)", min_seconds=1.0) as bar:
        d = printable(model, numeric=numeric, steps=bar)
    print(f"# {model.name}" + (f": {model.description}" if model.description.strip() else ""))
    if numeric:
        print(f"# at the URDF's inertial values; coefficients to {DIGITS} significant digits, "
              f"an entry's terms below {DROP:g} of its largest left out")
    for label, expr in (("M(q)", d.M), ("N(q, qdot)", d.N)):
        print(f"{label} =")
        print(d.latex(expr) if args.latex else sp.pretty(expr, use_unicode=True, wrap_line=False))
        print()
    return 0


def _duration(seconds: float) -> str:
    return (f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"
            if seconds < 7200 else f"{seconds / 3600:.0f} h")


def _numeric_summary(model) -> str:
    """M(q₀) and N(q₀, 0) at the middle of the joint limits, from the CasADi Functions."""
    import numpy as np

    from itogen.symbolic.codegen.workspace import Workspace

    ws = Workspace(model)
    q0 = np.where(np.isfinite(model.q_lower + model.q_upper),
                  (model.q_lower + model.q_upper) / 2, 0.0)
    M = np.array(ws.function("M")(q0, model.param_nominal))
    N = np.array(ws.function("N")(q0, np.zeros(model.n), model.param_nominal)).ravel()
    names = model.joint_labels or [str(j + 1) for j in range(model.n)]
    with np.printoptions(precision=6, suppress=False, linewidth=200):
        return "\n".join([
            f"# {model.name}: M and N at one state, numerically (the URDF's inertial values)",
            "q0 (the middle of each joint's limits) = "
            + ", ".join(f"{j} {v:.6g}" for j, v in zip(names, q0)),
            f"M(q0) =\n{M}", f"N(q0, qdot = 0) (gravity) =\n{N}"])


def cmd_generate(args) -> int:
    from itogen.runtime.core.progress import Progress
    from itogen.symbolic.codegen.committed import COMMITTED_MODELS, load_workspace
    from itogen.symbolic.codegen.writer import check_model, generate_model

    urdf_options(args)                                  # --lock without --urdf: refused
    given = args.model or args.model_file or args.urdf
    spaces = [_workspace(args)] if given else [load_workspace(name) for name in COMMITTED_MODELS]

    def each(make, verb):
        for ws in spaces:
            with Progress(1, f"{verb} {ws.model.name}", min_seconds=1.0) as bar:
                yield make(ws, args.out, steps=bar)

    if not args.check:
        for folder in each(generate_model, "generating"):
            print(f"wrote {folder}")
        return 0
    results = list(each(check_model, "checking"))
    for r in results:
        print(r.summary())
    if all(r.ok for r in results):
        return 0
    fix = "itogen generate" + ("" if args.out == "generated" else f" --out {args.out}")
    if given:
        fix += (f" --model {args.model}" if args.model else f" --model-file {args.model_file}"
                if args.model_file else f" --urdf {args.urdf}" + _urdf_flags(args))
    print(f"generated code is out of date; run `{fix}` and commit the result", file=sys.stderr)
    return 1


def _urdf_flags(args) -> str:
    """``--lock`` and ``--fix-inertia`` as given, for a command to print."""
    locks = "".join(f" --lock {name}" + ("" if value is None else f"={value!r}")
                    for name, value in args.lock or [])
    return locks + (" --fix-inertia" if args.fix_inertia else "")


def cmd_check(args) -> int:
    from itogen.runtime.checks import run_checks

    checks = run_checks(None if args.json else print, quick=args.quick, urdf=args.urdf,
                        urdf_options=urdf_options(args))
    if args.json:
        print(json.dumps({"checks": [c.as_dict() for c in checks]}, indent=2, ensure_ascii=False))
    else:
        failed = [c.name for c in checks if not c.passed]
        print(f"{len(checks) - len(failed)} of {len(checks)} checks pass"
              + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 0 if all(c.passed for c in checks) else 1


def cmd_simulate(args) -> int:
    from itogen.runtime.control.simulate import divergence_lines, loop_groups, simulate
    from itogen.runtime.core.scenario import scenario_and_model

    scenario, model = scenario_and_model(
        args.scenario, args.urdf, **urdf_options(args),
        groups=lambda manifest: loop_groups(manifest, args.law, args.observer))
    if "contact" in scenario.data:
        return _simulate_contact(args, scenario, model)
    if args.link is not None:
        raise ItogenError.naming("{link} names the link of the contact scenario: give it with "
                                 "{scenario} contact (or a scenario file with a [contact] "
                                 "table)")
    summary = simulate(scenario, args.law, seeds=args.seeds, observer=args.observer,
                       model=model, keep_runs=bool(args.out), **campaign_options(args))
    runs = summary.pop("_runs", None)
    for line in divergence_lines(summary):
        print(f"itogen: {line}", file=sys.stderr)
    if args.out:
        from itogen.runtime.control.plots import plot_run

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        for path in plot_run(runs[0], out, f"{scenario.name}_{args.law}",
                             " (simulation, seed 0)", law=args.law):
            print(f"wrote {path}", file=sys.stderr)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        from itogen.runtime.control.simulate import format_summary

        print(format_summary(summary))
    return 0


def _simulate_contact(args, scenario, model) -> int:
    from itogen.runtime.control.contact import format_contact, run_contact, write_contact
    from itogen.runtime.core.loader import read_manifest

    if args.urdf is None:
        raise ItogenError.naming("the contact scenario needs {urdf} PATH: the link's "
                                 "kinematics come from the robot's URDF")
    summary, result = run_contact(scenario, model, args.urdf, args.link, args.law,
                                  observer=args.observer, urdf_options=urdf_options(args))
    if args.out:
        joints = read_manifest(Path(model))["joint_names"]
        for path in write_contact(summary, result, args.out, joints):
            print(f"wrote {path}", file=sys.stderr)
    print(json.dumps(summary, indent=2) if args.json else format_contact(summary))
    return 0


def cmd_c_example(args) -> int:
    from itogen.runtime.control.c_example import write_c_example
    from itogen.runtime.core.scenario import scenario_and_model

    if args.urdf is None and args.scenario is None:
        args.scenario = "test-a"
    scenario, model = scenario_and_model(args.scenario, args.urdf, **urdf_options(args))
    out = write_c_example(args.out, law=args.law, scenario=scenario, model=model,
                          samples=args.samples)
    print(f"wrote {out}; build and run with `make -C {out} run` or "
          f"`cmake -S {out} -B {out}/build && cmake --build {out}/build --target run`")
    return 0


def cmd_estimate(args) -> int:
    from itogen.runtime.estimation.run import format_estimate, run_estimate

    if args.data and args.trials:
        raise ItogenError("--trials needs --scenario (Monte Carlo simulates new records)")
    if args.trials == 1 or args.trials < 0:
        raise ItogenError("--trials must be 0 or at least 2")
    campaign = campaign_options(args)
    if not args.trials and campaign_given(args):
        raise ItogenError("--executor, --scheduler, --workers, --checkpoint and --resume "
                          "apply to --trials M")
    scenario, model, options = args.scenario, args.model, urdf_options(args)
    if args.urdf:
        from itogen.runtime.core.loader import read_manifest
        from itogen.runtime.core.scenario import default_ch6_scenario, load_scenario
        from itogen.runtime.core.urdf import generated_for_urdf

        model = str(generated_for_urdf(args.urdf, **options))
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
    from itogen.runtime.estimation.run import run_simulate_slave

    print(f"wrote {run_simulate_slave(args.scenario, args.samples, args.out, args.seed)}")
    return 0


def cmd_force(args) -> int:
    from itogen.runtime.force.run import public, run_force, write_outputs

    model, link = args.model, None
    if args.urdf:
        from itogen.runtime.core.urdf import generated_for_urdf, link_kinematics_for

        model = str(generated_for_urdf(args.urdf, **urdf_options(args)))
        if args.link:
            link = (args.link, str(link_kinematics_for(args.urdf, args.link,
                                                       **urdf_options(args))))
    else:
        urdf_options(args)                              # --lock without --urdf: refused
        if args.link:
            raise ItogenError("--link needs --urdf PATH (the links are the URDF's)")
    summary = run_force(model, args.data, sigma_q=args.sigma_q, K_O=args.k_o,
                        cutoff=args.cutoff, alpha=args.alpha, link=link, tune=args.tune,
                        friction=not args.no_friction)
    if args.out:
        for path in write_outputs(summary, args.out):
            print(f"wrote {path}", file=sys.stderr)
    print(json.dumps(public(summary), indent=2, allow_nan=False) if args.json
          else _force_text(summary))
    return 0


def _friction_text(friction: dict) -> str:
    if not friction["declared"]:
        return "friction: the robot declares no Coulomb friction"
    values = ", ".join(f"{v:g}" for v in friction["declared"])
    if not friction["modelled"]:
        return f"friction: declared [{values}] N·m, left in τ_ext (--no-friction)"
    return (f"friction: declared [{values}] N·m, taken off as f_c tanh(q̇/v_ε), v_ε = "
            f"{friction['v_eps']:.3g} rad/s")


def _force_text(summary: dict) -> str:
    lv = summary["levels"]
    f = lv["sigma_f"]
    f = (f"{f:.3g}" if isinstance(f, float) else
         "[" + ", ".join(f"{v:.3g}" for v in f) + "] (per joint)")
    lines = [f"{summary['model']}: τ_ext from {summary['samples']} samples "
             f"(dt = {summary['dt']:g} s)",
             f"noise levels (estimated: {', '.join(lv['estimated'])}): σ_q = {lv['sigma_q']:.3g} "
             f"rad, σ_w = {lv['sigma_w']:.3g} N·m·s^½, σ_f = {f} N·m·s^-½",
             _friction_text(summary["friction"]),
             "model error floor in free motion (in each σ band) [N·m]: " + "; ".join(
                 f"{name} [" + ", ".join(f"{v:.2g}" for v in floor) + "]"
                 for name, floor in summary["model_error_floor"].items()),
             f"contact (χ², α = {summary['contact']['alpha']:g}): EKF "
             f"{len(summary['contact']['ekf'])} intervals, smoother "
             f"{len(summary['contact']['smoother'])}"]
    errors = summary.get("errors")
    if errors:
        lines.append(f"against the record's truth, from t = {errors['from_t']:g} s:")
    for name, entry in (errors or {}).items():
        if isinstance(entry, dict) and name != "against_mo_diff":
            parts = [f"{k} {v:.3g}" for k, v in entry.items() if isinstance(v, float)]
            lines.append(f"  {name}: " + ", ".join(parts))
    for name, entry in (errors or {}).get("against_mo_diff", {}).items():
        lines.append(f"  {name} / mo_diff: " + ", ".join(f"{k} {v:.2f}" for k, v in entry.items()))
    return "\n".join(lines)


def cmd_sensitivity(args) -> int:
    from itogen.runtime.sensitivity.run import format_sensitivity, run_sensitivity

    if args.trials < 2:
        raise ItogenError("--trials must be at least 2")
    options = campaign_options(args)
    result = run_sensitivity(args.scenario, law=args.law, trials=args.trials, out=args.out,
                             campaign=options, urdf=args.urdf, urdf_options=urdf_options(args))
    if args.out:
        Path(args.out, "sensitivity.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2) if args.json else format_sensitivity(result))
    return 0


def cmd_bench(args) -> int:
    from itogen.runtime.bench.run import format_bench, run_bench

    result = run_bench(quick=args.quick, scaling=not args.no_scaling)
    if args.out:
        from itogen.runtime.bench.scaling import plot_scaling

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "bench.json").write_text(json.dumps(result, indent=2) + "\n")
        if "scaling" in result:
            plot_scaling(result["scaling"], out / "scaling.png")
    print(json.dumps(result, indent=2) if args.json else format_bench(result))
    return 0


def cmd_reproduce(args) -> int:
    from itogen.runtime.report.reproduce import reproduce

    path = reproduce(Path(args.out), quick=args.quick)
    print(f"wrote {path}")
    return 0


COMMANDS = {"derive": cmd_derive, "generate": cmd_generate, "check": cmd_check,
            "simulate": cmd_simulate, "c-example": cmd_c_example, "estimate": cmd_estimate,
            "simulate-slave": cmd_simulate_slave, "force": cmd_force,
            "sensitivity": cmd_sensitivity,
            "bench": cmd_bench, "reproduce": cmd_reproduce}


def _message(exc: Exception) -> str:
    """The error's line, parameters spelt as flags; an OS error as 'PATH: what is wrong'
    instead of '[Errno N] ...'."""
    if getattr(exc, "template", None):
        return exc.spelt(flag)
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
