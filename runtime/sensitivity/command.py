"""``itogen sensitivity``: the closed loop's mean-square error predicted from its linearisation,
its terms, the bounds, the worst case in the parameters' box (thesis Ch. 5)."""

from __future__ import annotations

import json
from pathlib import Path

from itogen.runtime.core.arguments import add_urdf, add_urdf_options, urdf_options
from itogen.runtime.core.campaign_args import add_campaign_args, campaign_options
from itogen.runtime.core.errors import ItogenError


def add_sensitivity(p) -> None:
    from itogen.symbolic.sensitivity.error_dynamics import LAWS

    p.description = (
        "Predicted E‖ξ‖² of the closed loop from the linearisation of one sample (CasADi's "
        "exact Jacobian for the Phantom; for a URDF arm the chain rule through its blocks' "
        "Jacobians) with gains +10 % and θ at the upper corner of the ± box (Table 4.2's for "
        "the Phantom), the split X1…X4 of (5.23), the bounds (5.24–5.28), an AD gradient "
        "check, Monte Carlo, the printed A_t (5.9) against the exact one, the worst θ in the "
        "box, and the parameters ranked by their gradient. With --urdf, for that robot (its "
        "Chapter 5 functions are generated and compiled on first use, and cached: Panda took "
        "2 min 44 s the first time here, 1 min 48 s after).")
    p.add_argument("--scenario", metavar="test-a|test-b|FILE.toml",
                   help="default: test-a, or with --urdf the robot's default scenario")
    add_urdf(p,
                   "a robot's URDF (or the name of one that ships with itogen) instead of "
                        "the Phantom: θ is each link's mass, centre of mass and inertia and "
                        "each joint's damping")
    add_urdf_options(p)
    p.add_argument("--law", default="fixed", choices=LAWS,
                   help="the gain law whose loop is analysed (default: fixed)")
    p.add_argument("--trials", type=int, default=20, metavar="M",
                   help="Monte Carlo runs (default: 20)")
    p.add_argument("--out", metavar="DIR", help="write the figure and sensitivity.json")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    add_campaign_args(p, checkpoint=False)    # two campaigns: perturbed case and worst case


def run_sensitivity(args) -> int:
    from itogen.runtime.sensitivity import run as job

    if args.trials < 2:
        raise ItogenError("--trials must be at least 2")
    options = campaign_options(args)
    result = job.run_sensitivity(args.scenario, law=args.law, trials=args.trials, out=args.out,
                                 campaign=options, urdf=args.urdf,
                                 urdf_options=urdf_options(args))
    document = json.dumps(result.as_dict(), indent=2)
    if args.out:
        Path(args.out, "sensitivity.json").write_text(document + "\n")
    print(document if args.json else job.format_sensitivity(result))
    return 0
