"""``uavfdd bench [--json]``: estimator steps per second on one core, with filterpy as a reference."""

from __future__ import annotations

import argparse
import json


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="estimator throughput on one core (and filterpy's UKF for reference)",
                       description=__doc__)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--seconds", type=float, default=600.0, help="length of the 100 Hz flight to run (default 600)")
    p.add_argument("--method", default="dmae-ca", choices=("dmae-ca", "dmae", "dmae-uav"))
    p.add_argument("--filterpy-steps", type=int, default=3000)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..bench import format_result, run_bench

    r = run_bench(seconds=args.seconds, method=args.method, filterpy_steps=args.filterpy_steps)
    print(json.dumps(r.as_dict()) if args.json else format_result(r))
    return 0
