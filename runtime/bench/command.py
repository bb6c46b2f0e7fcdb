"""``itogen bench``: how fast the generated code runs, each figure beside its baseline measured
in the same run."""

from __future__ import annotations

import json
from pathlib import Path


def add_bench(p) -> None:
    p.description = (
        "Median of repeated runs for each figure, beside its baseline measured in the same "
        "run: the C control step, the closed loop, the MLE on a 10⁶-sample record, generation "
        "and compilation; then the scaling section — planar arms n = 2…7 and the UR5 and Panda "
        "URDFs, each generated, compiled cold and timed, exponents in n; for UR5 and Panda psi, "
        "M and psi_jac called from Python beside Pinocchio's aba, crba and "
        "computeABADerivatives, and psi's batch in states/s on one core and on all; and the "
        "flat (all-inlined) form "
        "of the Phantom's loop as baseline. Instruction counts (SX and valgrind) are "
        "machine-independent; times are this machine's.")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--quick", action="store_true",
                   help="fewer and shorter runs, no cold compile of the Phantom; scaling over "
                        "planar arms n = 2, 3 only (about 40 s on 2 cores, under a minute from "
                        "a cold cache)")
    p.add_argument("--no-scaling", action="store_true",
                   help="leave out the scaling section (planar arms n = 2…7 and UR5 and "
                        "Panda: generate, compile and time each; most of a full run, ~10 min "
                        "on 2 cores)")
    p.add_argument("--out", metavar="DIR",
                   help="also write DIR/bench.json and DIR/scaling.png (the log–log plot)")


def run_bench(args) -> int:
    from itogen.runtime.bench import run as job

    result = job.run_bench(quick=args.quick, scaling=not args.no_scaling)
    if args.out:
        from itogen.runtime.bench.scaling import plot_scaling

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "bench.json").write_text(json.dumps(result, indent=2, allow_nan=False) + "\n")
        if "scaling" in result:
            plot_scaling(result["scaling"], out / "scaling.png")
    print(json.dumps(result, indent=2, allow_nan=False) if args.json
          else job.format_bench(result))
    return 0
