"""``itogen identify``: its arguments, its checks of the records, and what it writes:
DIR/identified.urdf, DIR/identify.json and DIR/identify.png, all or nothing."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from itogen.runtime.core.arguments import add_urdf, add_urdf_options, urdf_options
from itogen.runtime.core.errors import ItogenError


def add_arguments(p) -> None:
    p.description = (
        "Identify a robot's inertial and friction parameters from a record of its encoders and "
        "commanded torques (the CSV `itogen force` reads: t,q_1..q_n,tau_1..tau_n, free "
        "motion), and write them back as a URDF. The base parameters of the joint-torque "
        "regressor are named as combinations of the standard ones; the rest keep the URDF's "
        "values. Methods: ml (default) — maximum likelihood through the force EKF's "
        "innovations on the raw encoders, the noise levels with it, σ from the CRLB; "
        "consistent — every link a real body (log-Cholesky), a log-det prior toward the URDF "
        "weighted on the validation record; wls — the classic IDIM-WLS on low-passed "
        "derivatives. Without --validate the record's last quarter is held out to validate on.")
    add_urdf(p.add_mutually_exclusive_group(required=True))
    add_urdf_options(p)
    p.add_argument("--data", required=True, metavar="REC.csv",
                   help="the record to identify from (free motion, no contact)")
    p.add_argument("--validate", metavar="REC.csv",
                   help="a second record to choose the prior's weight and report the torque "
                        "prediction error on (default: the last quarter of --data)")
    p.add_argument("--method", choices=("ml", "consistent", "wls"), default="ml",
                   help="the estimator (default: ml)")
    p.add_argument("--payload", metavar="LINK",
                   help="identify only a payload rigidly attached to LINK (10 parameters in "
                        "LINK's frame), the rest of the arm held at the URDF's values")
    p.add_argument("--fit-offsets", action="store_true",
                   help="fit the joints' friction offsets f_o too (a URDF cannot hold them: "
                        "they go to identify.json only, and a fitted offset takes up part of "
                        "g(q) that the URDF then lacks; default: held at 0)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="write DIR/identified.urdf, DIR/identify.json and DIR/identify.png")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def check_record(rec, source: str, count: int, n: int) -> None:
    """Refuse, in one line, a record that cannot identify ``count`` parameters: contact in it,
    too few samples, or still."""
    from itogen.runtime.force.run import intervals
    from itogen.runtime.identification.identify import STILL
    from itogen.runtime.identification.least_squares import CUTOFF_HZ, minimum_samples

    if rec.tau_ext is not None and np.any(np.abs(rec.tau_ext) > 0):
        spans = intervals(np.any(np.abs(rec.tau_ext) > 0, axis=1), rec.t)
        text = ", ".join(f"{a:g}–{b:g} s" for a, b in spans[:3]) + (" …" if len(spans) > 3
                                                                    else "")
        raise ItogenError(f"{source}: the record has contact (τ_ext ≠ 0) at {text}; "
                          "identification needs free motion: cut those spans out")
    needed = max(minimum_samples(CUTOFF_HZ, rec.dt), int(np.ceil(3 * count / n)))
    if len(rec.t) < needed:
        raise ItogenError(f"{source}: {len(rec.t)} samples are too few for {count} base "
                          f"parameters (at least {needed} at dt = {rec.dt:g} s)")
    if np.ptp(rec.q, axis=0).max() < STILL:
        raise ItogenError(f"{source}: the record is still (no joint moves {STILL:g} rad); "
                          "it excites no inertia: record an exciting trajectory "
                          "(`itogen excite`)")


def check_residual(model, rec, source: str) -> None:
    """Refuse a record whose torques leave the model's by far more than their noise over
    spans (:func:`~runtime.identification.identify.residual_spans`), naming the spans."""
    from itogen.runtime.identification.identify import residual_spans

    spans = residual_spans(model, rec)
    if spans:
        text = ", ".join(f"{a:.3g}–{b:.3g} s" for a, b in spans[:4]) + (
            " …" if len(spans) > 4 else "")
        raise ItogenError(f"{source}: the torque leaves the model's fit by over 3× its noise at "
                          f"{text} (contact, or a torque the model lacks); identification "
                          "needs free motion: cut those spans out")


def filter_model(urdf, options: dict, model):
    """The force EKF of the URDF's generated code, with θ taken from standard parameters."""
    from itogen.runtime.core.loader import load
    from itogen.runtime.core.urdf import generated_for_urdf
    from itogen.runtime.identification.likelihood import FilterModel

    gen = load(str(generated_for_urdf(urdf, **options)))
    if gen.theta_nominal.size != len(model.tree.layout.names):
        raise AssertionError("the generated model's θ is not the tree's")
    return FilterModel.of(gen, model)


def run(args) -> int:
    from itogen.runtime.core.writing import write_all
    from itogen.runtime.force.record import read_force_record
    from itogen.runtime.identification.identify import identify
    from itogen.runtime.identification.model import identification_model
    from itogen.runtime.identification.outputs import output_writers, summary_of, text_of

    options = urdf_options(args)
    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise ItogenError.naming(f"{{out}} {args.out} is a file, not a folder")
    model = identification_model(args.urdf, **options)
    rec = read_force_record(args.data, model.joints)
    validation = None if args.validate is None else read_force_record(args.validate,
                                                                       model.joints)
    count = 10 if args.payload else model.base.count
    check_record(rec, args.data, count, model.n)
    if validation is not None:
        check_record(validation, args.validate, 1, model.n)
    for record, source in ((rec, args.data), (validation, args.validate)):
        if record is not None:
            check_residual(model, record, source)
    fm = filter_model(args.urdf, options, model) if args.method == "ml" and not args.payload \
        else None
    result = identify(model, rec, validation, method=args.method, filter_model=fm,
                      payload=args.payload, offsets=args.fit_offsets)
    summary = summary_of(model, result, urdf=args.urdf, data=args.data,
                         validate=args.validate)
    for path in write_all(args.out, output_writers(model, result, summary)):
        print(f"wrote {path}", file=sys.stderr)
    print(json.dumps(summary, indent=2, allow_nan=False) if args.json else text_of(summary))
    return 0
