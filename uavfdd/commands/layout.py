"""``uavfdd layout [--out FILE]``: write the Foxglove layout shipped with the package (README, "Foxglove")."""

from __future__ import annotations

import argparse
import sys
from importlib import resources
from pathlib import Path

LAYOUT = "foxglove_layout.json"
DEFAULT_OUT = "uavfdd-foxglove-layout.json"


def layout_text() -> str:
    """The layout (Foxglove's layout JSON: panels by id and their arrangement), as shipped."""
    return resources.files("uavfdd").joinpath("data", LAYOUT).read_text(encoding="utf-8")


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "layout",
        help="write the Foxglove layout for uavfdd's topics (alerts, p_nf/p_af, f̂ ± σ, map, link health)",
        description=(
            "Write the Foxglove layout for the topics of uavfdd's MCAP files and live view: alerts in a log "
            "panel, p_nf/p_af, each sensor's reading and estimate with f̂ ± σ, the map and link health. "
            "In Foxglove: Layouts → Import from file."
        ),
    )
    p.add_argument("--out", metavar="FILE", default=DEFAULT_OUT,
                   help=f"where to write it ('-' for standard output; default {DEFAULT_OUT})")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    text = layout_text()
    if args.out == "-":
        sys.stdout.write(text)
        return 0
    out = Path(args.out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        print(f"uavfdd layout: {exc}", file=sys.stderr)
        return 2
    print(f"{out}: Foxglove layout written (Foxglove: Layouts → Import from file)")
    return 0
