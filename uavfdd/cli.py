"""Command line: ``uavfdd <command> …``. Thin: each command module parses and calls one library function.

Every command lives in ``uavfdd/commands/<name>.py`` with ``add_parser(subparsers)`` and
``run(args) -> int``. Modules are imported only when the CLI is built, never at package import.
"""

from __future__ import annotations

import argparse
import importlib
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
    "bench",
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


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
