"""``itogen check`` and ``itogen reproduce``: every capability's machine-checkable claims, and
the report of the thesis's experiments beside the thesis's own numbers."""

from __future__ import annotations

import json
from pathlib import Path

from itogen.runtime.core.arguments import add_urdf, add_urdf_options, urdf_options


def add_check(p) -> None:
    p.description = ("Run every check (thesis equations, sympy, closed forms, finite "
                     "differences, generated-code equivalence).")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--quick", action="store_true",
                   help="leave out the Monte Carlo checks, the Chapter 5 checks (they compile "
                        "its ~6 MB of C first) and the second committed model's generated-code "
                        "check")
    add_urdf(p,
                   "check a URDF robot's model instead: against Pinocchio (if installed), "
                        "psi_jac by central differences, the sympy twin (n ≤ 3)")
    add_urdf_options(p)


def run_check(args) -> int:
    from itogen.runtime.report.all_checks import run_checks

    checks = run_checks(None if args.json else print, quick=args.quick, urdf=args.urdf,
                        urdf_options=urdf_options(args))
    if args.json:
        print(json.dumps({"checks": [c.as_dict() for c in checks]}, indent=2, ensure_ascii=False))
    else:
        failed = [c.name for c in checks if not c.passed]
        print(f"{len(checks) - len(failed)} of {len(checks)} checks pass"
              + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 0 if all(c.passed for c in checks) else 1


def add_reproduce(p) -> None:
    p.description = "Run everything implemented and write OUT/report.md."
    p.add_argument("--out", metavar="DIR", default="results", help="(default: ./results)")
    p.add_argument("--quick", action="store_true",
                   help="shorter runs, the URDF sections on the double pendulum, Chapter 5 "
                        "left out (about 2 minutes on 2 cores from a cold cache)")


def run_reproduce(args) -> int:
    from itogen.runtime.report.reproduce import reproduce

    path = reproduce(Path(args.out), quick=args.quick)
    print(f"wrote {path}")
    return 0
