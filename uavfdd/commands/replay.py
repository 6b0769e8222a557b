"""``uavfdd replay LOG [--fast | --speed X]``: run a recorded flight through the monitor pipeline."""

from __future__ import annotations

import argparse

from .monitor import add_pipeline_arguments, run_pipeline_command


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "replay",
        help="replay a .tlog / .bin through the monitor (paced or --fast)",
        description=(
            "Run a MAVLink .tlog or ArduPilot .bin log through the same pipeline as 'uavfdd monitor': "
            "alerts on Zenoh, everything in MCAP. By default paced at real time on the vehicle clock; "
            "--speed X runs X times faster, --fast as fast as possible (with a progress bar on a terminal)."
        ),
    )
    p.add_argument("log", metavar="LOG")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--fast", action="store_true", help="as fast as possible")
    pace.add_argument("--speed", type=float, metavar="X", help="vehicle seconds per wall second (default 1)")
    add_pipeline_arguments(p, live=False)
    p.set_defaults(run=run, hard_exit=True)  # see uavfdd.cli.console_main
    return p


def run(args: argparse.Namespace) -> int:
    from ..monitor.runner import run_replay

    return run_pipeline_command("replay", run_replay, args.log, args)
