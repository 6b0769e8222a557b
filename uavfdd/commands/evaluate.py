"""``uavfdd evaluate [--out DIR] [--method NAME ...] [--quick] [--jobs N] [--seed N]``: every method on one
fixed, seeded scenario set (README, "UAV-grade telemetry: what the method can and cannot see"); writes
``DIR/evaluation.json`` and ``DIR/evaluation.md``."""

from __future__ import annotations

import argparse
import fnmatch
import sys
from dataclasses import replace


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "evaluate",
        help="measure every detection method on a fixed small-UAV scenario set (targets pass/fail)",
        description=(
            "Simulate a fixed, seeded set of small-UAV flights (light/moderate/severe turbulence; airspeed, AoA "
            "and sideslip steps, an icing ramp, stuck sensors, simultaneous faults, fault-free hours; with and "
            "without AoA/sideslip vanes), pass each through the real MAVLink ingest and the estimator, score "
            "them and write DIR/evaluation.json and DIR/evaluation.md (one row per method x scenario and a "
            "per-method summary with pass/fail per target). Prints the summary."
        ),
    )
    p.add_argument("--out", default="evaluation", metavar="DIR", help="output directory (default ./evaluation)")
    p.add_argument("--method", action="append", metavar="NAME",
                   help="estimator method (repeatable; default: every method the estimator knows)")
    p.add_argument("--quick", action="store_true",
                   help="reduced set for CI: moderate turbulence only, 10 min fault-free per variant")
    p.add_argument("--jobs", type=int, default=0, metavar="N", help="parallel processes (default: all cores)")
    p.add_argument("--seed", type=int, default=6, help="base seed of the scenario set (default 6)")
    p.add_argument("--fault-free-minutes", type=float, metavar="MIN",
                   help="fault-free minutes per turbulence level with vanes (default 60; quick 10)")
    p.add_argument("--fault-free-minutes-airspeed-only", type=float, metavar="MIN",
                   help="fault-free minutes per turbulence level without vanes (default 20; quick 10)")
    p.add_argument("--only", action="append", metavar="GLOB",
                   help="fly only the scenarios whose id matches GLOB (repeatable, e.g. 'light/airspeed_blocked*'; "
                        "seeds as in the whole set; a linear-airframe id starts with 'linear/')")
    p.add_argument("--airframe", action="append", choices=("kinematic", "linear"), metavar="NAME",
                   help="airframe that flies the set (repeatable): kinematic (default; gusts move only the air "
                        "data) or linear (they move the aircraft); the linear flights' ids start with 'linear/'")
    p.add_argument("--no-progress", action="store_true", help="do not print progress to stderr")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    from ..evaluate import (
        EvaluateError,
        EvaluateSettings,
        evaluate,
        format_classes_md,
        format_summary_md,
    )

    if args.jobs < 0:
        print("uavfdd evaluate: --jobs must be >= 0", file=sys.stderr)
        return 2
    try:
        settings = EvaluateSettings(out=args.out, methods=tuple(args.method or ()), quick=args.quick,
                                    jobs=args.jobs, seed=args.seed, fault_free_minutes=args.fault_free_minutes,
                                    fault_free_minutes_airspeed_only=args.fault_free_minutes_airspeed_only,
                                    airframes=tuple(args.airframe or ("kinematic",)))
        if args.only:
            chosen = tuple(sc for sc in settings.default_set() if any(fnmatch.fnmatchcase(sc.id, g) for g in args.only))
            if not chosen:
                raise EvaluateError(f"no scenario id matches {args.only}")
            settings = replace(settings, scenarios=chosen)

        tty = sys.stderr.isatty()

        def progress(done: int, total: int, scenario: str) -> None:
            if tty:
                print(f"\r[{done}/{total}] {scenario:<40}", end="" if done < total else "\n", file=sys.stderr, flush=True)
            else:
                print(f"[{done}/{total}] {scenario}", file=sys.stderr, flush=True)

        doc = evaluate(settings, None if args.no_progress else progress)
    except (EvaluateError, OSError) as exc:
        print(f"uavfdd evaluate: {exc}", file=sys.stderr)
        return 2
    print(format_summary_md(doc["summary"]))
    print("\nPer fault class:\n" + format_classes_md(doc))
    s = doc["settings"]
    print(f"\n{s['flights']} flights, {s['flight_hours']:.2f} flight hours per method, {s['wall_s']:.0f} s wall "
          f"on {s['jobs']} process(es); wrote {args.out}/evaluation.json and {args.out}/evaluation.md")
    return 0
