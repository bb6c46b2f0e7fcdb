"""``itogen simulate`` and ``itogen c-example``: the closed loop in Monte Carlo (or pressing a
surface), and a self-contained C program that runs one generated control step."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from itogen.runtime.core.arguments import add_urdf, add_urdf_options, urdf_options
from itogen.runtime.core.campaign_args import add_campaign_args, campaign_options
from itogen.runtime.core.errors import ItogenError


def add_simulate(p) -> None:
    from itogen.symbolic.control.registry import REGISTRY

    p.description = ("Simulate a scenario (plant, EKF, gain law, computed torque) over seeds "
                     "0..N-1 and print per-joint RMS errors.")
    p.add_argument("--scenario", metavar="test-a|test-b|contact|FILE.toml",
                   help="required unless --urdf is given (contact: with --urdf and --link, "
                        "see --link; otherwise the robot's default — a "
                        "reference around the middle of the joint limits that the effort limits "
                        "can drive, acceleration noise σ_a on every joint, the computed-torque "
                        "gains of Test A in acceleration units and the workbook PD scaled by "
                        "each joint's apparent inertia; docs/control.md). A "
                        "FILE.toml for a URDF robot gives only what it changes")
    add_urdf(p)
    add_urdf_options(p)
    p.add_argument("--law", default="lyapunov", choices=REGISTRY.law_names(),
                   help="the gain law (default: lyapunov; thesis is the law as printed, "
                        "fixed has Kp = ω0² I, Kd = 2ζ0ω0 I)")
    p.add_argument("--observer", choices=REGISTRY.observer_names(),
                   help="override the scenario's observer (workbook uses its low-pass filter)")
    p.add_argument("--link", metavar="NAME",
                   help="the link that touches the surface, with --scenario contact (the "
                        "robot's default scenario, 4 s, the link pressing a compliant plane "
                        "across its path twice; a FILE.toml with a [contact] table sets "
                        "stiffness, damping, friction, where the plane lies) and --urdf; "
                        "--out DIR then writes DIR/contact.csv, a record `itogen force --data` "
                        "reads, with the true τ_ext")
    p.add_argument("--seeds", type=int, default=5, metavar="N", help="(default: 5)")
    p.add_argument("--out", metavar="DIR", help="also write figures and summary.json to DIR")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    add_campaign_args(p)


def run_simulate(args) -> int:
    from itogen.runtime.control.simulate import loop_groups, simulate
    from itogen.runtime.control.summary_text import divergence_lines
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
        from itogen.runtime.control.summary_text import format_summary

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


def add_c_example(p) -> None:
    from itogen.symbolic.control.registry import REGISTRY

    p.description = ("Write DIR with the generated sources of one law, a hand-written C loop, "
                     "a Makefile (-std=c99 -Wall -Wextra -Werror -O2), the inputs of a "
                     "simulated run and the outputs Python computed for them. With --force: "
                     "the force observer instead (the EKF's step and the fixed lag in C, "
                     "DIR/force_observer RECORD.csv > out.csv), at the levels `itogen force "
                     "--json` estimated, with a record and Python's online columns for it.")
    p.add_argument("--law", default="lyapunov", choices=REGISTRY.law_names(),
                   help="the gain law (default: lyapunov; thesis is the law as printed, "
                        "fixed has Kp = ω0² I, Kd = 2ζ0ω0 I)")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--scenario", metavar="test-a|test-b|FILE.toml",
                   help="(default: test-a, or the URDF's default scenario with --urdf)")
    add_urdf(p)
    add_urdf_options(p)
    p.add_argument("--samples", type=int, metavar="N",
                   help="samples of the recorded run the program replays (default: 2000; "
                        "with --force, all of --data's)")
    force = p.add_argument_group("the force observer (--force)")
    force.add_argument("--force", action="store_true",
                       help="write the force observer's program (needs --urdf, --levels and "
                            "--data)")
    force.add_argument("--levels", metavar="FORCE_JSON",
                       help="what `itogen force --json` printed for a record of this arm: "
                            "the noise levels (and an --imm run's two modes), the lag, the σ band "
                            "and α the program runs at")
    force.add_argument("--data", metavar="FILE.csv",
                       help="a force record: the folder's record.csv, and Python's online "
                            "columns for it its expected.csv")
    force.add_argument("--lag", metavar="DURATION",
                       help="the online estimate's lag (default: the one in --levels)")


def run_c_example(args) -> int:
    from itogen.runtime.control.c_example import write_c_example
    from itogen.runtime.core.scenario import scenario_and_model

    if args.force:
        return _run_force_example(args)
    for flag in ("levels", "data", "lag"):
        if getattr(args, flag) is not None:
            raise ItogenError(f"--{flag} is the force observer's: add --force")
    if args.urdf is None and args.scenario is None:
        args.scenario = "test-a"
    scenario, model = scenario_and_model(args.scenario, args.urdf, **urdf_options(args))
    out = write_c_example(args.out, law=args.law, scenario=scenario, model=model,
                          samples=2000 if args.samples is None else args.samples)
    print(f"wrote {out}; build and run with `make -C {out} run` or "
          f"`cmake -S {out} -B {out}/build && cmake --build {out}/build --target run`")
    return 0


def _run_force_example(args) -> int:
    from itogen.runtime.core.urdf import generated_for_urdf
    from itogen.runtime.force.c_example import write_force_example

    missing = [f"--{flag}" for flag in ("urdf", "levels", "data")
               if getattr(args, flag) is None]
    if missing:
        raise ItogenError(f"--force needs {', '.join(missing)} (the arm, what `itogen force "
                          "--json` printed for a record of it, and a record to check against)")
    if args.scenario is not None:
        raise ItogenError("--scenario is the control example's; --force runs a record")
    from itogen.runtime.core.loader import read_manifest
    from itogen.runtime.force.levels import read_levels
    from itogen.runtime.force.record import read_force_record

    read_levels(args.levels)                            # refused before any code is generated
    model = generated_for_urdf(args.urdf, **urdf_options(args))
    joints = read_manifest(Path(model))["joint_names"]
    read_force_record(args.data, joints)
    out = write_force_example(args.out, model=model, levels=args.levels, data=args.data,
                              samples=args.samples, lag=args.lag)
    print(f"wrote {out}; build and check with `make -C {out} check`, or "
          f"`cmake -S {out} -B {out}/build && cmake --build {out}/build && "
          f"(cd {out}/build && ctest)`; run it with `{out}/force_observer RECORD.csv > out.csv`")
    return 0
