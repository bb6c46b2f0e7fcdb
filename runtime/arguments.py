"""The ``itogen`` command's arguments: subcommands, options and their choices (read from the
registries), and how a library parameter an error names is spelt as a flag."""

from __future__ import annotations

import argparse

from itogen.runtime.core.campaign_args import add_campaign_args
from itogen.runtime.core.errors import ItogenError

DESCRIPTION = """\
itogen — CasADi symbolic model-to-code toolchain for stochastic robot control and estimation.
A robot is written once as kinetic and potential energy; itogen derives M(q) and N(q, qdot),
generates C and serialized CasADi Functions, and checks them against the thesis."""


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line (exit 2), not a usage dump."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def _lock(text: str) -> tuple[str, float | None]:
    """``JOINT`` or ``JOINT=VALUE`` of ``--lock``: the joint and its position [rad or m]."""
    name, given, value = text.partition("=")
    if not name:
        raise argparse.ArgumentTypeError(f"{text!r}: give JOINT or JOINT=VALUE")
    if not given:
        return name, None
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: VALUE must be a number [rad or m]") from None


def _add_urdf_options(p):
    """``--lock`` and ``--fix-inertia``: how the model of ``--urdf`` is made."""
    p.add_argument("--lock", metavar="JOINT[=VALUE]", action="append", type=_lock,
                   help="with --urdf: hold JOINT fixed at VALUE [rad or m] (default: the "
                        "middle of its limits, 0 if it has none); repeatable")
    p.add_argument("--fix-inertia", action="store_true",
                   help="with --urdf: repair an inertia that is not physical as MuJoCo's "
                        "balanceinertia does (its principal moments set to their mean) "
                        "instead of refusing the file")


def urdf_options(args) -> dict:
    """``lock`` and ``fix_inertia`` for :func:`~symbolic.dynamics.models.from_urdf` from the parsed
    arguments; they need ``--urdf``, and a joint is locked once."""
    locks, fix = getattr(args, "lock", None) or [], getattr(args, "fix_inertia", False)
    if (locks or fix) and not getattr(args, "urdf", None):
        raise ItogenError.naming("{lock} and {fix_inertia} apply to the model of {urdf} PATH")
    names = [name for name, _ in locks]
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise ItogenError.naming(f"{{lock}} names joint {twice[0]!r} twice")
    return {"lock": dict(locks) or None, "fix_inertia": fix}


def _add_model_args(p, *, required: bool):
    from itogen.symbolic.dynamics.models.catalogue import builtin_names

    g = p.add_mutually_exclusive_group(required=required)
    g.add_argument("--model", metavar="NAME",
                   help="built-in model: " + ", ".join(builtin_names()))
    g.add_argument("--model-file", metavar="PATH",
                   help="a Python file defining build() -> symbolic.dynamics.lagrangian.RobotModel")
    g.add_argument("--urdf", metavar="PATH",
                   help="a fixed-base robot's URDF (revolute, continuous, prismatic, fixed "
                        "and mimic joints; meshes are not read)")
    _add_urdf_options(p)


def build_parser() -> argparse.ArgumentParser:
    from itogen.runtime.estimation.estimate import METHODS
    from itogen.symbolic.control.registry import REGISTRY
    from itogen.symbolic.sensitivity.error_dynamics import LAWS as SENSITIVITY_LAWS

    parser = _Parser(prog="itogen", description=DESCRIPTION,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)

    p = sub.add_parser("derive", help="print the derived M(q) and N(q, qdot)",
                       description="Print M(q) and N(q, qdot) from the sympy derivation: "
                                   "exactly, in the parameters θ, for a built-in model or a "
                                   "model file; at the URDF's inertial values, to 6 digits, "
                                   "for --urdf.")
    _add_model_args(p, required=True)
    p.add_argument("--latex", action="store_true", help="print LaTeX instead of pretty text")
    p.add_argument("--symbolic", action="store_true",
                   help="with --urdf of more than 3 joints: derive M and N symbolically anyway "
                        "(minutes; without it, their values at one state are printed)")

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
    _add_urdf_options(p)

    p = sub.add_parser(
        "simulate", help="closed-loop Monte Carlo through the generated control loop",
        description="Simulate a scenario (plant, EKF, gain law, computed torque) over seeds "
                    "0..N-1 and print per-joint RMS errors.")
    p.add_argument("--scenario", metavar="test-a|test-b|contact|FILE.toml",
                   help="required unless --urdf is given (contact: with --urdf and --link, "
                        "see --link; otherwise the robot's default — a "
                        "reference around the middle of the joint limits that the effort limits "
                        "can drive, acceleration noise σ_a on every joint, Test A's gains "
                        "scaled by each joint's apparent inertia; README \"Your robot from a "
                        "URDF\"). A FILE.toml for a URDF robot gives only what it changes")
    p.add_argument("--urdf", metavar="PATH",
                   help="a robot's URDF; its code is generated on first use into the cache")
    _add_urdf_options(p)
    p.add_argument("--law", default="lyapunov", choices=REGISTRY.law_names())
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

    p = sub.add_parser(
        "c-example", help="write a self-contained C program running a generated control step",
        description="Write DIR with the generated sources of one law, a hand-written C loop, "
                    "a Makefile (-std=c99 -Wall -Wextra -Werror -O2), the inputs of a simulated "
                    "run and the outputs Python computed for them.")
    p.add_argument("--law", default="lyapunov", choices=REGISTRY.law_names())
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--scenario", metavar="test-a|test-b|FILE.toml",
                   help="(default: test-a, or the URDF's default scenario with --urdf)")
    p.add_argument("--urdf", metavar="PATH",
                   help="a robot's URDF; its code is generated on first use into the cache")
    _add_urdf_options(p)
    p.add_argument("--samples", type=int, default=2000, metavar="N", help="(default: 2000)")

    p = sub.add_parser(
        "estimate", help="estimate a slave robot's PD gains and the environment force (Ch. 6)",
        description="Maximum-likelihood estimate of the slave's Kp, Kd (and σ_E) with "
                    "Cramér–Rao bounds, from a simulated record (--scenario) or from your own "
                    "recorded data (--data FILE.csv|.npz with columns t,qm_1..qm_n,qs_1..qs_n,"
                    "tau_1..tau_n, in any order; tau = master torque).")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scenario", metavar="ch6|FILE.toml",
                     help="simulate a record (default with --urdf: a default master–slave "
                          "scenario for that robot, Kp = 100 I, Kd = 14 I in acceleration units)")
    src.add_argument("--data", metavar="FILE")
    p.add_argument("--urdf", metavar="PATH",
                   help="a robot's URDF as the model (its code generated once into the cache)")
    _add_urdf_options(p)
    p.add_argument("--model", metavar="NAME", help="generated model (default: the scenario's, "
                                                     "or phantom_omni for --data)")
    p.add_argument("--samples", type=int, metavar="N",
                   help="record length, at least 3 (default: the scenario's)")
    p.add_argument("--method", default="ls", choices=METHODS)
    p.add_argument("--sigma-e", type=float, metavar="S",
                   help="known σ_E > 0 [N·m·s^½]; estimated jointly when omitted")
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
        "force", help="the external joint torque from encoders and commanded torques",
        description="Estimate τ_ext(t) of one arm from a record of encoder positions and "
                    "commanded torques: the EKF over [q; q̇; τ_ext] (online), the RTS smoother "
                    "over it (offline), each with its σ, and the momentum observer on the EKF's "
                    "velocity and on low-passed encoder differences. The noise levels are "
                    "estimated from the record by maximum likelihood (σ_q too unless given); "
                    "contact is a χ² test of τ̂_ext against its covariance. The record is a CSV "
                    "t,q_1..q_n,tau_1..tau_n (manifest order; or q_<joint>, tau_<joint>), "
                    "optionally with the truth tau_ext_1..n.")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--urdf", metavar="PATH",
                   help="the arm's URDF (its code generated once into the cache)")
    g.add_argument("--model", metavar="NAME", help="a generated model")
    _add_urdf_options(p)
    p.add_argument("--data", required=True, metavar="FILE.csv|BAG",
                   help="a CSV record, or a ROS 2 bag (folder, .db3 or .mcap) of "
                        "sensor_msgs/JointState (position, effort; joints matched by name)")
    p.add_argument("--link", metavar="NAME",
                   help="with --urdf: also the force [N] at this link's origin that explains "
                        "τ̂_ext, f = (J_vᵀ)⁺ τ̂_ext, with its σ (columns e_force_x…z)")
    p.add_argument("--sigma-q", type=float, metavar="S",
                   help="the encoders' noise [rad] (default: estimated from the record)")
    p.add_argument("--k-o", type=float, default=25.0, metavar="K",
                   help="the momentum observers' gain K_O [1/s] (default: 25)")
    p.add_argument("--cutoff", type=float, default=20.0, metavar="HZ",
                   help="the low-pass of the differenced encoders [Hz] (default: 20)")
    p.add_argument("--tune", action="store_true",
                   help="with a record that has its truth: the momentum observers at their "
                        "best K_O and cutoff on it (a 7 × 6 grid), the yardstick of the others")
    p.add_argument("--no-friction", action="store_true",
                   help="leave the URDF's Coulomb friction (<dynamics friction>) in τ_ext "
                        "instead of taking f_c tanh(q̇/v_ε) off the commanded torque")
    p.add_argument("--alpha", type=float, default=1e-3,
                   help="the χ² contact test's false-alarm probability per sample "
                        "(default: 1e-3)")
    p.add_argument("--out", metavar="DIR", help="write DIR/force.csv and DIR/force.png")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")

    p = sub.add_parser(
        "sensitivity", help="mean-square error, its terms, bounds and worst case (Ch. 5)",
        description="Predicted E‖ξ‖² of the closed loop from the linearisation of one "
                    "sample (CasADi's exact Jacobian for the Phantom; for a URDF arm the chain "
                    "rule through its blocks' Jacobians) with gains +10 % and θ at the upper "
                    "corner of the ± box (Table 4.2's for the Phantom), the split X1…X4 of "
                    "(5.23), the bounds (5.24–5.28), an AD gradient check, Monte Carlo, the "
                    "printed A_t (5.9) against the exact one, the worst θ in the box, and "
                    "the parameters ranked by their gradient. With --urdf, for that robot (its "
                    "Chapter 5 functions are generated and compiled on first use, and cached: "
                    "Panda took 2 min 44 s the first time here, 1 min 48 s after).")
    p.add_argument("--scenario", metavar="test-a|test-b|FILE.toml",
                   help="default: test-a, or with --urdf the robot's default scenario")
    p.add_argument("--urdf", metavar="PATH",
                   help="a robot's URDF instead of the Phantom: θ is each link's mass, centre "
                        "of mass and inertia and each joint's damping")
    _add_urdf_options(p)
    p.add_argument("--law", default="fixed", choices=SENSITIVITY_LAWS)
    p.add_argument("--trials", type=int, default=20, metavar="M",
                   help="Monte Carlo runs (default: 20)")
    p.add_argument("--out", metavar="DIR", help="write the figure and sensitivity.json")
    p.add_argument("--json", action="store_true")
    add_campaign_args(p, checkpoint=False)    # two campaigns: perturbed case and worst case

    p = sub.add_parser(
        "bench", help="benchmark the generated code against its baselines",
        description="Median of repeated runs for each figure, beside its baseline measured in "
                    "the same run: the C control step, the closed loop, the MLE on a 10⁶-sample "
                    "record, generation and compilation; then the scaling section — planar arms "
                    "n = 2…7 and the UR5 and Panda URDFs of a source checkout, each generated, "
                    "compiled cold and timed, exponents in n; for UR5 and Panda psi, M and "
                    "psi_jac called from Python beside Pinocchio's aba, crba and "
                    "computeABADerivatives, and psi's batch in states/s; and the flat "
                    "(all-inlined) form of the Phantom's loop as baseline. "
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


#: How the CLI spells the library parameters that errors name (default: ``--name-with-dashes``).
FLAGS = {"out_root": "--out"}


def flag(parameter: str) -> str:
    """How the CLI spells a library parameter that an error names."""
    return FLAGS.get(parameter, "--" + parameter.replace("_", "-"))
