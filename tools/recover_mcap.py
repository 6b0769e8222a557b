"""Rewrite an unfinished MCAP file (monitor killed, power lost) as a finished, indexed one.

Usage: ``python tools/recover_mcap.py IN.mcap OUT.mcap``. Keeps every complete chunk up to the first
truncated or corrupt record; see :func:`uavfdd.sinks.mcap_sink.recover`.
"""

from __future__ import annotations

import argparse
import sys

from uavfdd.sinks.mcap_sink import recover


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("input", metavar="IN", help="unfinished MCAP file")
    parser.add_argument("output", metavar="OUT", help="finished MCAP file to write")
    parser.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    args = parser.parse_args(argv)
    try:
        n = recover(args.input, args.output, compression=args.compression)
    except (OSError, ValueError) as exc:
        print(f"recover_mcap: {exc}", file=sys.stderr)
        return 1
    print(f"recovered {n} messages into {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
