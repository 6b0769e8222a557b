"""``uavfdd demo``: simulated faulty flight → live monitor → Zenoh + MCAP → summary against the truth."""

from __future__ import annotations

import argparse
import sys

from .monitor import add_pipeline_arguments, report_error, settings_from_args


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from ..monitor.demo import DEFAULT_FAULTS

    p = subparsers.add_parser(
        "demo",
        help="one command, no aircraft: simulated faulty flight monitored live, scored against the truth",
        description=(
            "Start the simulated vehicle streaming MAVLink over loopback UDP with turbulence and faults, monitor it "
            "with the live pipeline (Zenoh on tcp/127.0.0.1:7447 unless told otherwise, MCAP under logs/), print "
            "alerts as they are raised and end with a summary against the injected faults. Default: uav profile, "
            f"light turbulence, 80 s at 4x, faults {' and '.join(DEFAULT_FAULTS)}."
        ),
    )
    p.add_argument("--duration", type=float, default=80.0, help="flight time, s (default 80)")
    p.add_argument("--speed", type=float, default=4.0, help="flight seconds per wall second (default 4)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--turbulence", default="light", help="none|light|moderate|severe or Table I case 1-4 (default light)")
    p.add_argument("--fault", action="append", metavar="SPEC",
                   help="sensor:kind:t_on:t_off:magnitude as for 'uavfdd simulate' (repeatable; replaces the defaults)")
    p.add_argument("--tlog", metavar="PATH", help="where the simulator writes its log (default beside the MCAP)")
    add_pipeline_arguments(p, live=False)
    p.set_defaults(run=run, hard_exit=True)  # see uavfdd.cli.console_main
    return p


def run(args: argparse.Namespace) -> int:
    from ..config import ConfigError
    from ..ingest import IngestError
    from ..monitor.demo import DEFAULT_FAULTS, DemoSettings, run_demo
    from ..sinks.zenoh_sink import ZenohSinkError

    speed, args.speed = args.speed, None  # the demo's --speed paces the simulator, not a replay
    try:
        settings = DemoSettings(
            monitor=settings_from_args(args),
            profile=args.profile or "uav",
            turbulence=args.turbulence,
            duration=args.duration,
            speed=speed,
            seed=args.seed,
            faults=tuple(args.fault) if args.fault else DEFAULT_FAULTS,
            tlog=args.tlog or "",
        )
        summary = run_demo(settings)
    except (ConfigError, IngestError, ZenohSinkError, ValueError, OSError) as exc:
        return report_error("demo", exc)
    print(summary.format())
    for _, text in summary.pipeline.failures:
        print(f"uavfdd demo: {text}", file=sys.stderr)
    return summary.pipeline.exit_code
