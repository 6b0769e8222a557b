"""``uavfdd review LOG|DIR... --out DIR``: post-flight reports (HTML + PNG + MCAP), one or many flights."""

from __future__ import annotations

import argparse
import sys

from ..estimator.methods import METHODS


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "review",
        help="post-flight review: HTML report, figures and MCAP per flight; index and CSV for many",
        description=(
            "Review flights from .tlog, DataFlash .bin, PX4 .ulg or monitor .mcap files (directories are searched "
            "recursively). Each flight gets OUT/NAME/report.html (self-contained, opens offline), its figures "
            "as PNG and NAME.review.mcap. With several flights they run in parallel and OUT/index.html and "
            "OUT/flights.csv summarise them. A NAME.truth.json beside a log (from 'uavfdd simulate') adds "
            "detection delay, false alarms and estimation error."
        ),
    )
    p.add_argument("logs", nargs="+", metavar="LOG|DIR")
    p.add_argument("--out", default="review", metavar="DIR", help="output directory (default ./review)")
    p.add_argument("--method", choices=METHODS, help="estimator method (default dmae-uav)")
    p.add_argument("--profile", choices=("uav", "paper"), help="noise profile (default uav)")
    p.add_argument("--config", metavar="FILE", help="TOML settings ([estimator], [alerts], [ingest], [review])")
    p.add_argument("--jobs", type=int, metavar="N", help="parallel processes for many flights (default: all cores)")
    p.add_argument("--dask", metavar="SCHEDULER_ADDRESS", help="run the flights on a Dask cluster (tcp://host:8786)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--from-mcap-estimates", dest="estimates", action="store_const", const="mcap",
                     help="MCAP input: use the estimates recorded in it (the default when it has any)")
    src.add_argument("--rerun", dest="estimates", action="store_const", const="rerun",
                     help="MCAP input: run the estimator again over its raw telemetry")
    p.add_argument("--no-mcap", action="store_true", help="do not write the review MCAP")
    p.add_argument("--no-png", action="store_true", help="do not write the figures as PNG (the page has them)")
    p.add_argument("--no-truth", action="store_true", help="ignore NAME.truth.json files")
    p.set_defaults(run=run, estimates=None)
    return p


def run(args: argparse.Namespace) -> int:
    from ..config import ConfigError
    from ..review.collect import ReviewInputError
    from ..review.run import ReviewSettings, with_profile_limits
    from ..review.session import run_review
    from ..settings import load_aggregate

    if args.jobs is not None and args.jobs < 1:
        print("uavfdd review: --jobs must be at least 1", file=sys.stderr)
        return 2
    try:
        review_overrides = {"out_dir": args.out, "estimates": args.estimates}
        if args.no_mcap:
            review_overrides["write_mcap"] = False
        if args.no_png:
            review_overrides["write_png"] = False
        if args.no_truth:
            review_overrides["use_truth"] = False
        estimator_overrides = {"method": args.method, "profile": args.profile}
        overrides = {"review": review_overrides, "estimator": estimator_overrides}
        # [review] for its own fields, [estimator] [alerts] [ingest] for its components; other tables ignored
        settings = load_aggregate(ReviewSettings, args.config, overrides, table="review", strict=False)
        settings = with_profile_limits(settings)
    except (ConfigError, ValueError) as exc:
        print(f"uavfdd review: {exc}", file=sys.stderr)
        return 2
    try:
        return run_review(args.logs, settings, jobs=args.jobs, dask_address=args.dask)
    except (ReviewInputError, RuntimeError, OSError) as exc:
        print(f"uavfdd review: {exc}", file=sys.stderr)
        return 2
