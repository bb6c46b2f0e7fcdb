"""``itogen derive`` and ``itogen generate``: a robot's M(q) and N(q, q̇) for reading, and its
generated code (C, serialized Functions, manifest.json)."""

from __future__ import annotations

import sys

from itogen.runtime.core.arguments import add_model_args, urdf_options

#: Joints up to which ``derive --urdf`` prints M and N symbolically without being asked: a
#: 3-joint URDF takes 20–40 s (chain_prismatic, finger_edu), a 6-joint one minutes.
DERIVE_JOINTS = 3


def add_derive(p) -> None:
    add_model_args(p, required=True)
    p.add_argument("--latex", action="store_true", help="print LaTeX instead of pretty text")
    p.add_argument("--symbolic", action="store_true",
                   help="with --urdf of more than 3 joints: derive M and N symbolically anyway "
                        "(minutes; without it, their values at one state are printed)")


def add_generate(p) -> None:
    add_model_args(p, required=False)
    p.add_argument("--out", metavar="DIR", default="generated",
                   help="output root; the model goes to DIR/<model>/ (default: ./generated)")
    p.add_argument("--check", action="store_true",
                   help="regenerate into a temporary folder and exit 1 if DIR differs")


def model_of(args):
    """The model of ``--model``, ``--model-file`` or ``--urdf`` (a URDF's notes on stderr)."""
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
    return Workspace(model_of(args), options) if options else Workspace(model_of(args))


def run_derive(args) -> int:
    import sympy as sp

    from itogen.runtime.core.progress import Progress
    from itogen.symbolic.dynamics.printing import DIGITS, DROP, estimated_seconds, printable

    model = model_of(args)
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


def run_generate(args) -> int:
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
