"""The command-line options of a campaign (``--executor``, ``--scheduler``, ``--workers``,
``--checkpoint``, ``--resume``) and their translation into the keywords of
:func:`runtime.core.campaign.run_campaign`."""

from __future__ import annotations

import argparse

from itogen.runtime.core.errors import ItogenError


def _positive_int(text: str) -> int:
    if not text.strip().isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return int(text)


def add_campaign_args(parser: argparse.ArgumentParser, *, checkpoint: bool = True) -> None:
    """The options of a multi-run command (``--seeds``, ``--trials``); ``checkpoint=False``
    leaves out ``--checkpoint`` and ``--resume`` (a command that runs several campaigns)."""
    g = parser.add_argument_group("campaign (where and how the runs are computed)")
    g.add_argument("--executor", choices=("auto", "processes", "serial"),
                   help="local processes, one per core; in this process; or auto (default): "
                        "processes when the first chunk shows the campaign is long enough")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on the Dask cluster at ADDRESS, e.g. tcp://host:8786 "
                        "(needs itogen[distributed])")
    g.add_argument("--workers", type=_positive_int, metavar="N",
                   help="run on a local Dask cluster of N worker processes (loopback only)")
    if not checkpoint:
        parser.set_defaults(checkpoint=None, resume=False)
        return
    g.add_argument("--checkpoint", metavar="DIR", help="write each finished chunk to DIR")
    g.add_argument("--resume", action="store_true",
                   help="continue the campaign in --checkpoint DIR, computing only what is "
                        "missing")


def campaign_given(args: argparse.Namespace) -> bool:
    """True when any :func:`add_campaign_args` option was given."""
    return any(getattr(args, name) not in (None, False) for name in
               ("executor", "scheduler", "workers", "checkpoint", "resume"))


def campaign_options(args: argparse.Namespace) -> dict:
    """The :func:`run_campaign` keywords of parsed :func:`add_campaign_args` options."""
    dask = args.scheduler is not None or args.workers is not None
    if args.scheduler is not None and args.workers is not None:
        raise ItogenError("give --scheduler or --workers, not both")
    if dask and args.executor is not None:
        raise ItogenError("--executor does not combine with --scheduler or --workers "
                          "(they run on Dask)")
    if args.resume and args.checkpoint is None:
        raise ItogenError("--resume needs --checkpoint DIR")
    return {"executor": "dask" if dask else args.executor or "auto",
            "scheduler": args.scheduler, "workers": args.workers,
            "checkpoint": args.checkpoint, "resume": args.resume}
