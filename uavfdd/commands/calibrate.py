"""``uavfdd calibrate LOG... --out VEHICLE.toml``: learn a vehicle's air-data sensors from its clean flights
(README, "Real sensors"); ``uavfdd monitor/replay --vehicle VEHICLE.toml`` starts from them."""

from __future__ import annotations

import argparse
import sys


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "calibrate",
        help="learn a vehicle's air-data sensors (noise, resolution, rate, lag) from its flights -> VEHICLE.toml",
        description=(
            "Run each log (.tlog or .bin) through the monitor's estimator and learn, per air-data sensor, its "
            "white noise, the turbulence it sees, its resolution, its rate and its lag behind the model, from "
            "segments of the flight fitted alone; segments that disagree with the others (a fault, a stuck "
            "sensor) are rejected and listed. Writes the [vehicle] table that --vehicle (or --config) reads."
        ),
    )
    p.add_argument("logs", nargs="+", metavar="LOG")
    p.add_argument("--out", required=True, metavar="VEHICLE.toml", help="file to write")
    p.add_argument("--segment", type=float, default=30.0, metavar="S", help="segment length, s (default 30)")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ..estimator.vehicle_file import to_toml
    from ..sensor_calibration import calibrate

    if not args.segment > 0:
        print("uavfdd calibrate: --segment must be > 0", file=sys.stderr)
        return 2
    try:
        cal = calibrate(list(args.logs), segment_s=args.segment)
    except (ValueError, OSError) as exc:
        print(f"uavfdd calibrate: {exc}", file=sys.stderr)
        return 2
    if not cal.vehicle.channels:
        print("uavfdd calibrate: no air-data sensor could be learned (was the vehicle airborne?)", file=sys.stderr)
        return 1
    Path(args.out).write_text(to_toml(cal.vehicle))
    print(cal.report())
    print(f"wrote {args.out}")
    return 0
