"""Command line: ``uavfdd <command> …``. Thin: each command module parses and calls one library function.

Every command lives in ``uavfdd/commands/<name>.py`` with ``add_parser(subparsers)`` and
``run(args) -> int``. Modules are imported only when the CLI is built, never at package import.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

COMMANDS = (
    "demo",
    "monitor",
    "replay",
    "subscribe",
    "simulate",
    "review",
    "reproduce",
    "evaluate",
    "benchmark",
    "calibrate",
    "bench",
    "keys",
    "layout",
    "inject",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uavfdd",
        description="Air-data sensor fault detection and diagnosis for MAVLink aircraft (DMAE, Lu et al. 2021).",
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"uavfdd {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"uavfdd.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"uavfdd.commands.{name}":
                raise
            continue
        module.add_parser(sub)
    return parser


def _run(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the command; returns its exit code (usable in-process, e.g. tests)."""
    parser = build_parser()
    return _run(parser, parser.parse_args(argv))


def console_main() -> None:
    """The ``uavfdd`` console script and ``python -m uavfdd``.

    Commands that talk Zenoh (monitor, replay, demo, subscribe) finish every sink themselves — MCAP
    closed, Zenoh session closed — and then leave with ``os._exit``: Zenoh's native runtime threads
    can still be winding down when the interpreter finalises, and a thread forced out of native code
    there aborts the process ("FATAL: exception not rethrown", exit 134) after a perfectly clean run.
    """
    parser = build_parser()
    args = parser.parse_args()
    rc = _run(parser, args)
    if getattr(args, "hard_exit", False):
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(rc)
    sys.exit(rc)


if __name__ == "__main__":  # pragma: no cover
    console_main()
