"""``uavfdd benchmark DIR [--method NAME ...] [--out OUT] [--jobs N]``: every method over a folder of logs
with truth files, one comparison table (README, "Side by side with the autopilots"); writes
``OUT/benchmark.md``, ``OUT/benchmark.csv`` and ``OUT/benchmark.json``."""

from __future__ import annotations

import argparse
import sys


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "benchmark",
        help="run every method (uavfdd's and the autopilots' checks) over a folder of logs with truth files",
        description=(
            "For every NAME.tlog or NAME.bin in DIR with a NAME.truth.json beside it (the format uavfdd simulate "
            "writes), ingest the log once, run every method on it (the DMAE methods and the autopilot baselines "
            "px4 and ardupilot), score the alerts against the truth and write one comparison table: per fault "
            "class the faults detected, the median delay and the smallest fault detected, and the false alarms "
            "per hour of airborne fault-free time. Prints the table."
        ),
    )
    p.add_argument("folder", metavar="DIR", help="folder of logs with NAME.truth.json beside each")
    p.add_argument("--out", default="benchmark", metavar="OUT", help="output folder (default ./benchmark)")
    p.add_argument("--method", action="append", metavar="NAME",
                   help="method (repeatable; default: every method the estimator knows)")
    p.add_argument("--jobs", type=int, default=1, metavar="N", help="parallel processes, 0 = all cores (default 1)")
    p.add_argument("--profile", default="uav", choices=("uav", "paper"), help="the DMAE methods' noise profile")
    p.add_argument("--no-progress", action="store_true", help="do not print progress to stderr")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    from ..benchmark import BenchmarkError, BenchmarkSettings, benchmark, format_class_md

    def progress(done: int, total: int, name: str) -> None:
        print(f"[{done}/{total}] {name}", file=sys.stderr, flush=True)

    try:
        settings = BenchmarkSettings(folder=args.folder, out=args.out, methods=tuple(args.method or ()),
                                     jobs=args.jobs, profile=args.profile)
        doc = benchmark(settings, None if args.no_progress else progress)
    except (BenchmarkError, OSError) as exc:
        print(f"uavfdd benchmark: {exc}", file=sys.stderr)
        return 2
    s = doc["settings"]
    print(format_class_md(doc["table"], s["methods"]))
    for note in s["notes"]:
        print(f"note: {note}", file=sys.stderr)
    errors = sum(1 for r in doc["rows"] if r.get("error"))
    print(f"\n{len(s['flights'])} flights, {s['wall_s']:.0f} s wall on {s['jobs']} process(es); wrote "
          f"{args.out}/benchmark.md, benchmark.csv and benchmark.json" + (f"; {errors} rows with errors" if errors else ""))
    return 1 if errors else 0
