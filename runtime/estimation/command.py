"""``itogen estimate`` and ``itogen simulate-slave``: the slave's PD gains and the environment
force of a master–slave record (thesis Ch. 6), and a simulated record to try them on."""

from __future__ import annotations

import json
from pathlib import Path

from itogen.runtime.core.arguments import add_urdf, add_urdf_options, urdf_options
from itogen.runtime.core.campaign_args import add_campaign_args, campaign_given, campaign_options
from itogen.runtime.core.errors import ItogenError


def add_estimate(p) -> None:
    from itogen.runtime.estimation.estimate import METHODS

    p.description = ("Maximum-likelihood estimate of the slave's Kp, Kd (and σ_E) with "
                     "Cramér–Rao bounds, from a simulated record (--scenario) or from your own "
                     "recorded data (--data FILE.csv|.npz with columns t,qm_1..qm_n,qs_1..qs_n,"
                     "tau_1..tau_n, in any order; tau = master torque). For one arm's external "
                     "torque from its own encoders and commanded torques, see `itogen force`.")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scenario", metavar="ch6|FILE.toml",
                     help="simulate a record (default with --urdf: a default master–slave "
                          "scenario for that robot, Kp = 100 I, Kd = 14 I in acceleration units)")
    src.add_argument("--data", metavar="FILE",
                     help="your own record: a CSV t,qm_1..qm_n,qs_1..qs_n,tau_1..tau_n or an "
                          ".npz of t, qm, qs, tau (model: phantom_omni unless --urdf or "
                          "--model)")
    add_urdf(p)
    add_urdf_options(p)
    p.add_argument("--model", metavar="NAME", help="generated model (default: the scenario's, "
                                                     "or phantom_omni for --data)")
    p.add_argument("--samples", type=int, metavar="N",
                   help="record length, at least 3 (default: the scenario's)")
    p.add_argument("--method", default="ls", choices=METHODS,
                   help="ls: the exact conditional Gaussian MLE, weighted least squares of "
                        "(6.27) (default); nlp: IPOPT on the same likelihood (6.16/6.28); "
                        "linearized: the thesis's AR(2) form (6.13–6.24) about q_s = q_m, "
                        "biased by O(δq)")
    p.add_argument("--sigma-e", type=float, metavar="S",
                   help="known σ_E > 0 [N·m·s^½]; estimated jointly when omitted")
    p.add_argument("--structure", default="full", choices=("full", "diagonal"),
                   help="diagonal: off-diagonal gains fixed at 0 (with --method nlp)")
    p.add_argument("--trials", type=int, default=0, metavar="M",
                   help="Monte Carlo over M independent simulated records")
    p.add_argument("--seed", type=int, default=0,
                   help="the simulated record's noise seed (default: 0)")
    p.add_argument("--out", metavar="DIR", help="write figures and force_estimate.csv")
    p.add_argument("--json", action="store_true", help="print the estimate as JSON")
    add_campaign_args(p)


def run_estimate(args) -> int:
    from itogen.runtime.estimation import run as job

    if args.data and args.trials:
        raise ItogenError("--trials needs --scenario (Monte Carlo simulates new records)")
    if args.trials == 1 or args.trials < 0:
        raise ItogenError("--trials must be 0 or at least 2")
    campaign = campaign_options(args)
    if not args.trials and campaign_given(args):
        raise ItogenError("--executor, --scheduler, --workers, --checkpoint and --resume "
                          "apply to --trials M")
    scenario, model, options = args.scenario, args.model, urdf_options(args)
    data = None
    if args.data:                       # every input checked before any code is generated
        from itogen.runtime.core.records import read_record

        data = read_record(args.data)
    if args.urdf:
        from itogen.runtime.core.loader import read_manifest
        from itogen.runtime.core.records import DataError
        from itogen.runtime.core.scenario import default_ch6_scenario, load_scenario
        from itogen.runtime.core.urdf import generated_for_urdf, urdf_joint_names

        joints = urdf_joint_names(args.urdf, **options)
        if data is not None and data.n != len(joints):
            raise DataError(f"{args.data}: {data.n} joints but {args.urdf} has {len(joints)} "
                            f"({', '.join(joints)})")
        model = str(generated_for_urdf(args.urdf, **options))
        if scenario is not None:
            scenario = load_scenario(scenario, kind="ch6", model=model)
        elif args.data is None:
            scenario = default_ch6_scenario(read_manifest(Path(model)), model)
    elif args.scenario is None and args.data is None:
        raise ItogenError("give --scenario (ch6 or a .toml file), --data FILE or --urdf PATH")
    result = job.run_estimate(scenario=scenario, data=data, model=model,
                              samples=args.samples, method=args.method, sigma_e=args.sigma_e,
                              structure=args.structure, trials=args.trials, out=args.out,
                              seed=args.seed, campaign=campaign)
    print(json.dumps(result, indent=2) if args.json else job.format_estimate(result))
    return 0


def add_simulate_slave(p) -> None:
    p.description = ("Simulate the master–slave system and write the record that "
                     "`itogen estimate --data` reads.")
    p.add_argument("--scenario", default="ch6", metavar="ch6|FILE.toml",
                   help="the master–slave scenario (default: ch6, the thesis's §6.5)")
    p.add_argument("--samples", type=int, metavar="N",
                   help="record length (default: the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="the noise seed (default: 0)")
    p.add_argument("--out", required=True, metavar="FILE.csv")


def run_simulate_slave(args) -> int:
    from itogen.runtime.estimation import run as job

    print(f"wrote {job.run_simulate_slave(args.scenario, args.samples, args.out, args.seed)}")
    return 0
